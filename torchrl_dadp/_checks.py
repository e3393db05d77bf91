"""The value checks shared by the library's entry points and the apps' settings checks."""

from __future__ import annotations

import math

from torchrl_dadp.files import is_plain_name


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


def _positive(value) -> bool:
    return is_finite_non_negative(value) and value > 0


def _gains(value) -> bool:
    return (
        isinstance(value, (tuple, list))
        and len(value) == 2
        and all(map(is_finite_non_negative, value))
    )


# The one table of value rules: the library's settings checks (PlannerSpec, the losses' and
# apps' entry points) and the apps' config checks name a rule here, so one key has one meaning
# and one message everywhere. A rule name ending in "?" also accepts None.
RULES = {
    "count": (is_count, "an integer >= 1"),
    "count0": (lambda v: is_count(v, 0), "an integer >= 0"),
    "non_negative": (is_finite_non_negative, "a finite non-negative number"),
    "positive": (_positive, "a positive number"),
    "unit": (lambda v: is_finite_non_negative(v) and v <= 1, "a number in [0, 1]"),
    "fraction": (lambda v: _positive(v) and v <= 1, "a number in (0, 1]"),
    "open_fraction": (lambda v: _positive(v) and v < 1, "a number in (0, 1)"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "seed": (lambda v: is_count(v, 0), "an integer >= 0 (a seed)"),
    "gains": (_gains, "two finite non-negative numbers"),
    "key": (lambda v: isinstance(v, str) and bool(v), "a non-empty entry name"),
    "name": (
        is_plain_name,
        "a plain name (letters, digits, '.', '_', '-'; not starting with '.'), not a path",
    ),
}


# the settings every example app has (dadp, baselines, dynamics), each app adding its own
APP_RULES = {
    "seed": "seed",
    "threads": "count?",
    "deterministic": "bool",
    "logger.exp_name": "name",
    "logger.log_interval": "count",
}


def check_value(key: str, value, rule: str, *, none: str = "None") -> None:
    """``value`` of the setting ``key`` against :data:`RULES`'s ``rule`` (``"count?"``: None too,
    described as ``none``), or one ``ValueError`` ``"key=value: expected ..."``.

    Examples:
        >>> check_value("optim.steps", 5, "count")
        >>> check_value("optim.steps", 0, "count")
        Traceback (most recent call last):
        ...
        ValueError: optim.steps=0: expected an integer >= 1
        >>> check_value("planner.replan_every", 0, "count?", none="None (plan once)")
        Traceback (most recent call last):
        ...
        ValueError: planner.replan_every=0: expected an integer >= 1, or None (plan once)
    """
    optional = rule.endswith("?")
    accepts, what = RULES[rule.rstrip("?")]
    if (optional and value is None) or accepts(value):
        return
    raise ValueError(f"{key}={value!r}: expected {what}" + (f", or {none}" if optional else ""))


def check_settings(lookup, rules) -> None:
    """Every ``key: rule`` of ``rules`` (:func:`check_value`), the value of ``key`` read by
    ``lookup(key)`` (an app's config: ``lambda k: OmegaConf.select(cfg, k)``); the first bad
    value raises."""
    for key, rule in rules.items():
        check_value(key, lookup(key), rule)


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
