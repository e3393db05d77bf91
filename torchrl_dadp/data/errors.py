"""Errors raised by the offline-data layer."""

from __future__ import annotations

__all__ = ["DatasetError"]


class DatasetError(ValueError):
    """An offline dataset that cannot be used as it is.

    The message always names the origin (file, dataset id or object), the key
    or value at fault and what was expected.
    """
