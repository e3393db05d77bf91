"""Small file helpers shared by every writer of the package (no other package imports)."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "atomic_path",
    "check_file_name",
    "is_plain_name",
    "publish_folder",
    "save_torch_atomic",
    "sha256_of",
    "sync_tree",
    "write_text_atomic",
]

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _fsync(path: Path, *, directory: bool = False) -> None:
    """Flush ``path`` (a file, or a folder's entries) to disk; a failure raises, so that nothing
    unsynced is published. The one exception: a folder that this OS cannot open (Windows), where
    there is nothing to sync."""
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        if directory and os.name == "nt":
            return
        raise
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sync_tree(path: str | os.PathLike) -> None:
    """Flush every file and folder under ``path`` (and ``path``) to disk, deepest first: a folder
    published by a rename afterwards is complete after a crash. A failed ``fsync`` raises."""
    path = Path(path)
    if not path.is_dir():
        _fsync(path)
        return
    for folder, _, names in os.walk(path, topdown=False):
        for name in names:
            if not os.path.islink(os.path.join(folder, name)):
                _fsync(Path(folder, name))
        _fsync(Path(folder), directory=True)


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2  # <linux/fs.h>


def _exchange(a: Path, b: Path) -> bool:
    """Swap the paths ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``); ``False``
    where the OS or the file system has no such call (nothing was changed then)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:  # glibc < 2.28
        return False
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(a), None, str(b))


def publish_folder(staged: str | os.PathLike, final: str | os.PathLike) -> Path:
    """Put the complete folder ``staged`` in the place of ``final`` (same file system).

    Every file of ``staged`` is flushed to disk first (:func:`sync_tree`); a new ``final`` takes
    the name in one rename; an existing one is swapped with it in one atomic step (Linux's
    ``renameat2`` exchange) and removed only afterwards, so that at every instant ``final`` is the
    whole old folder or the whole new one, a kill or power loss included. Where the exchange is
    not available, the old folder is moved aside to ``.<name>.old-<pid>`` and removed once the
    new one is in place (a crash between the two renames leaves it there, under that name).
    """
    staged, final = Path(staged), Path(final)
    sync_tree(staged)
    final.parent.mkdir(parents=True, exist_ok=True)
    if not final.exists():
        os.rename(staged, final)
    elif _exchange(staged, final):
        _fsync(final.parent, directory=True)
        shutil.rmtree(staged)  # the old folder, now under the staged name
    else:
        aside = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.rename(final, aside)
        os.rename(staged, final)
        _fsync(final.parent, directory=True)
        shutil.rmtree(aside)
    _fsync(final.parent, directory=True)
    return final


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; move it onto ``path`` on success.

    The file is complete or absent: the temporary file is flushed to disk (``fsync``) before it
    takes ``path``'s name in one step, and the folder entry is synced after. With
    ``overwrite=False`` the name is taken by ``os.link``, which fails when ``path`` appeared in
    the meantime, so two writers cannot replace each other's file.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
        PermissionError / OSError: the folder cannot be written.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        if tmp.exists():  # mkstemp creates 0600; give the file the usual umask permissions
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
            _fsync(tmp)
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(f"{path} exists; pass overwrite=True to replace it") from None
            except OSError:  # no hard links on this file system: check, then rename
                if path.exists():
                    raise FileExistsError(
                        f"{path} exists; pass overwrite=True to replace it"
                    ) from None
                os.replace(tmp, path)
        _fsync(path.parent, directory=True)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all (:func:`atomic_path`, replacing a previous
    file): a reader, or a run killed mid-write, never sees half a results file."""
    with atomic_path(path, overwrite=True) as tmp:
        tmp.write_text(text)
    return Path(path)


def save_torch_atomic(obj, path: str | os.PathLike, *, overwrite: bool = True) -> Path:
    """``torch.save(obj)`` to ``path`` whole or not at all (:func:`atomic_path`), with the same
    bytes for the same object: ``torch.save`` names the archive's records after the file it is
    given (here the random temporary name), after nothing when given an open file.

    Examples:
        >>> import tempfile, torch
        >>> folder = Path(tempfile.mkdtemp())
        >>> a = save_torch_atomic({"x": torch.ones(2)}, folder / "a.pt")
        >>> b = save_torch_atomic({"x": torch.ones(2)}, folder / "b.pt")
        >>> sha256_of(a) == sha256_of(b)
        True
    """
    import torch  # this module imports no package at import time

    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "wb") as f:
        torch.save(obj, f)
    return Path(path)


def is_plain_name(value) -> bool:
    """Whether ``value`` can name a file inside a folder (:func:`check_file_name`)."""
    return isinstance(value, str) and bool(_NAME.fullmatch(value))


def check_file_name(value: str, what: str) -> str:
    """``value`` if it can name a file inside a folder (letters, digits, ``.``, ``_``, ``-``, not
    starting with a dot: no ``/``, no ``..``), else a ``ValueError`` naming ``what``.

    Names that become paths (a pretrained bundle's name, an evaluation's tag) go through this
    before any path is built from them.

    Examples:
        >>> check_file_name("maze2d-umaze", "pretrained name")
        'maze2d-umaze'
        >>> check_file_name("../secrets", "eval.tag")
        Traceback (most recent call last):
        ...
        ValueError: eval.tag='../secrets': expected a plain name (letters, digits, '.', '_', '-'; not starting with '.'), not a path
    """
    if not is_plain_name(value):
        raise ValueError(
            f"{what}={value!r}: expected a plain name (letters, digits, '.', '_', '-'; not "
            "starting with '.'), not a path"
        )
    return value


def sha256_of(path: str | os.PathLike, *, chunk: int = 1 << 20) -> str:
    """The SHA-256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()
