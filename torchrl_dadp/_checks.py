"""The value checks shared by the library's entry points and the apps' settings checks."""

from __future__ import annotations

import math


def is_count(value, least: int = 1) -> bool:
    """Whether ``value`` is an integer (not a bool) >= ``least``."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= least


def is_finite_non_negative(value) -> bool:
    """Whether ``value`` is a finite real number (not a bool) >= 0."""
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value >= 0
    )
