"""The shipped bundles' folder and their SHA-256 digests: a bundle file is read only when its
digest is the one recorded (``assets/pretrained/SHA256SUMS``, or a ``.sha256`` file beside it)."""

from __future__ import annotations

import os
from pathlib import Path

from torchrl_dadp.checkpoints import (
    CheckpointError,
)
from torchrl_dadp.files import sha256_of

PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "assets" / "pretrained"


# the SHA-256 of every shipped bundle (sha256sum's format), checked when one is read
DIGESTS_FILE = PRETRAINED_DIR / "SHA256SUMS"


def _digest_lines(file: Path) -> dict[str, str]:
    """``{file name: SHA-256}`` of a ``sha256sum`` file; a line that is not ``<64 hex digits>
    <name>`` is a :class:`CheckpointError` naming the file and the line."""
    out = {}
    for number, line in enumerate(file.read_text().splitlines(), 1):
        if not line.strip():
            continue
        digest, _, name = line.strip().partition(" ")
        name = name.strip().lstrip("*")
        if not (len(digest) == 64 and all(c in "0123456789abcdef" for c in digest) and name):
            raise CheckpointError(
                f"{file}: line {number} is not a SHA-256 line ('<64 lowercase hex digits>  "
                f"<file name>'): {line[:80]!r}"
            )
        out[name] = digest
    return out


def recorded_digests() -> dict[str, str]:
    """``{file name: SHA-256}`` of the shipped bundles (``DIGESTS_FILE``)."""
    return _digest_lines(DIGESTS_FILE) if DIGESTS_FILE.is_file() else {}


def digest_path(path: str | os.PathLike) -> Path:
    """Where a bundle outside the package keeps its SHA-256: ``<bundle>.sha256`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.name}.sha256")


def write_bundle_digest(path: str | os.PathLike) -> str:
    """Record a bundle's SHA-256 in :func:`digest_path` (``sha256sum``'s format), as
    :func:`export_pretrained` does: do it by hand only for a file you trust. Returns it."""
    from torchrl_dadp.files import write_text_atomic

    path = Path(path)
    digest = sha256_of(path)
    write_text_atomic(digest_path(path), f"{digest}  {path.name}\n")
    return digest


def check_bundle_digest(path: Path) -> None:
    """Refuse a bundle read by path whose bytes are not the ones its :func:`digest_path` records
    (a corrupted copy, a truncated download), or that has none."""
    side = digest_path(path)
    if not side.is_file():
        raise CheckpointError(
            f"{path}: no {side.name} beside it (the SHA-256 that export_pretrained writes with a "
            "bundle, checked when it is read): copy it with the bundle, export the bundle again, "
            "or record it with torchrl_dadp.pretrained.write_bundle_digest(path) if you trust "
            "the file"
        )
    recorded = _digest_lines(side)
    if path.name not in recorded:
        raise CheckpointError(f"{side}: holds no SHA-256 for {path.name} ({sorted(recorded)})")
    actual = sha256_of(path)
    if actual != recorded[path.name]:
        raise CheckpointError(
            f"{path}: SHA-256 {actual} is not the {recorded[path.name]} recorded in {side}: the "
            "file is corrupted or was replaced"
        )


def check_shipped_digest(path: Path) -> None:
    """Refuse a shipped bundle whose bytes are not the ones recorded in the package (a corrupted
    download, a truncated file or a replaced one)."""
    recorded = recorded_digests().get(path.name)
    if recorded is None:
        raise CheckpointError(
            f"{path}: a shipped bundle without a recorded SHA-256 in {DIGESTS_FILE}; record it "
            "with record_digest(path) when shipping it"
        )
    actual = sha256_of(path)
    if actual != recorded:
        raise CheckpointError(
            f"{path}: SHA-256 {actual} is not the {recorded} recorded in {DIGESTS_FILE}: the file "
            "is corrupted or was replaced; reinstall the package"
        )


def record_digest(path: str | os.PathLike) -> str:
    """Record a bundle's SHA-256 in ``DIGESTS_FILE`` (shipping it: the bundle must lie in
    ``PRETRAINED_DIR``); returns the digest."""
    from torchrl_dadp.files import atomic_path

    path = Path(path)
    if path.resolve().parent != PRETRAINED_DIR:
        raise ValueError(f"{path}: only bundles in {PRETRAINED_DIR} are shipped")
    digests = {**recorded_digests(), path.name: sha256_of(path)}
    with atomic_path(DIGESTS_FILE, overwrite=True) as tmp:
        tmp.write_text("".join(f"{d}  {n}\n" for n, d in sorted(digests.items())))
    return digests[path.name]
