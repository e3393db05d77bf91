"""Normalized scores: ``100 · (R − ref_min) / (ref_max − ref_min)``.

Reference returns:

* D4RL (``d4rl/infos.py`` ``REF_MIN_SCORE`` / ``REF_MAX_SCORE``): the
  mujoco-py ``maze2d-*-v1`` envs and the gym-MuJoCo locomotion envs. All
  hopper/halfcheetah/walker2d datasets share one pair per env.
* Minari (``D4RL/pointmaze/*-v2`` metadata): gymnasium-robotics PointMaze,
  whose reward radius (0.45) and start distribution differ from D4RL's, so
  the two sets are not interchangeable.

Further pairs (e.g. the references measured on this package's own evaluation
envs) are added with :func:`register_reference_score`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ReferenceScore",
    "normalized_score",
    "reference_score",
    "register_reference_score",
    "known_reference_scores",
]


@dataclass(frozen=True)
class ReferenceScore:
    """Returns of the random (``min``) and expert (``max``) reference policies."""

    min: float
    max: float
    source: str


_D4RL = "D4RL infos.py"
_MINARI = "Minari D4RL/pointmaze-v2 metadata"

_REFERENCES: dict[str, ReferenceScore] = {
    "maze2d-umaze-v1": ReferenceScore(23.85, 161.86, _D4RL),
    "maze2d-medium-v1": ReferenceScore(13.13, 277.39, _D4RL),
    "maze2d-large-v1": ReferenceScore(6.7, 273.99, _D4RL),
    "maze2d-umaze-dense-v1": ReferenceScore(68.537689, 193.66285642381482, _D4RL),
    "maze2d-medium-dense-v1": ReferenceScore(44.264742, 297.4552547777125, _D4RL),
    "maze2d-large-dense-v1": ReferenceScore(30.569041, 303.4857382709002, _D4RL),
    "hopper": ReferenceScore(-20.272305, 3234.3, _D4RL),
    "halfcheetah": ReferenceScore(-280.178953, 12135.0, _D4RL),
    "walker2d": ReferenceScore(1.629008, 4592.3, _D4RL),
    "pointmaze-umaze-v2": ReferenceScore(13.49, 218.70, _MINARI),
    "pointmaze-umaze-dense-v2": ReferenceScore(59.25, 223.97, _MINARI),
    "pointmaze-medium-v2": ReferenceScore(17.66, 361.05, _MINARI),
    "pointmaze-medium-dense-v2": ReferenceScore(49.24, 368.81, _MINARI),
    "pointmaze-large-v2": ReferenceScore(3.55, 462.26, _MINARI),
    "pointmaze-large-dense-v2": ReferenceScore(27.17, 481.53, _MINARI),
    "pointmaze-open-v2": ReferenceScore(7.20, 229.86, _MINARI),
    "pointmaze-open-dense-v2": ReferenceScore(70.73, 229.43, _MINARI),
}
# Locomotion names match by env prefix: "hopper-medium-v2", "Hopper-v5", ...
_PREFIX_KEYS = ("hopper", "halfcheetah", "walker2d")


def _canonical(name: str) -> str:
    key = name.strip().lower()
    # Minari ids: "D4RL/pointmaze/umaze-v2" -> "pointmaze-umaze-v2".
    if key.startswith("d4rl/"):
        key = key[len("d4rl/") :]
    return key.replace("/", "-")


def register_reference_score(
    name: str, ref_min: float, ref_max: float, *, source: str, overwrite: bool = False
) -> None:
    """Add a reference pair under ``name`` (case-insensitive)."""
    if not ref_max > ref_min:
        raise ValueError(
            f"reference scores for {name!r} need ref_max > ref_min, got {ref_min}, {ref_max}"
        )
    key = _canonical(name)
    if (
        key in _REFERENCES
        and not overwrite
        and _REFERENCES[key] != ReferenceScore(float(ref_min), float(ref_max), source)
    ):
        raise ValueError(f"reference scores for {name!r} exist; pass overwrite=True")
    _REFERENCES[key] = ReferenceScore(float(ref_min), float(ref_max), source)


def known_reference_scores() -> dict[str, ReferenceScore]:
    """A copy of the registered reference pairs, by canonical name."""
    return dict(_REFERENCES)


def reference_score(name: str) -> ReferenceScore:
    """The reference pair for a dataset or env ``name``.

    Examples:
        >>> reference_score("hopper-medium-v2").max
        3234.3
    """
    key = _canonical(name)
    if key in _REFERENCES:
        return _REFERENCES[key]
    for prefix in _PREFIX_KEYS:
        if key.startswith(prefix):
            return _REFERENCES[prefix]
    known = ", ".join(sorted(_REFERENCES))
    raise ValueError(
        f"no reference scores for {name!r}; known names: {known} "
        "(locomotion names match by prefix, e.g. 'hopper-medium-v2')"
    )


def normalized_score(name: str, episode_return):
    """``100 · (R − ref_min) / (ref_max − ref_min)`` for dataset/env ``name``.

    ``episode_return`` may be a float, a numpy array or a tensor; the result has
    the same type.

    Examples:
        >>> round(normalized_score("maze2d-umaze-v1", 161.86), 6)
        100.0
        >>> normalized_score("walker2d-medium-v2", 1.629008)
        0.0
    """
    ref = reference_score(name)
    return 100.0 * (episode_return - ref.min) / (ref.max - ref.min)
