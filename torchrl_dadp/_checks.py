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


class MissingEntryError(KeyError):
    """A ``KeyError`` that prints its message as written (``KeyError``'s own ``str`` is the
    message's ``repr``: quotes escaped, wrapped in quotes)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def entry_names(tensordict) -> list[str]:
    """The leaf keys a user can name in ``tensordict`` (nested keys dotted), without the private
    entries of a module's state (a key part starting with ``_``, e.g. the planner's ``_plan``).

    Examples:
        >>> from tensordict import TensorDict
        >>> import torch
        >>> td = TensorDict({"obs": torch.zeros(1), "planner": {"_plan": torch.zeros(1)}}, [])
        >>> td["next", "reward"] = torch.zeros(1)
        >>> entry_names(td)
        ['next.reward', 'obs']
    """
    keys = tensordict.keys(include_nested=True, leaves_only=True)
    parts = [(key,) if isinstance(key, str) else tuple(key) for key in keys]
    return sorted(".".join(p) for p in parts if not any(k.startswith("_") for k in p))
