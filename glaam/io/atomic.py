"""Write-then-rename, so a crash or Ctrl-C never leaves a half-written output.

An output that cannot be written raises :class:`~glaam.errors.OutputError`
naming the final path (never the temporary one) and the OS's reason;
:func:`output_folder` and :func:`output_file` check a command's ``--out``
before any work is done.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from glaam.errors import OutputError


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def output_folder(path: str | os.PathLike) -> Path:
    """Make the output folder ``path`` (and its parents) and check that files can be created in it.

    Raises :class:`~glaam.errors.OutputError` for a path that exists and is
    not a folder (a file, ``/dev/null``), that cannot be made (under
    ``/proc``, a read-only file system) or that refuses new files.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot write to {path}: it exists and is not a folder")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"cannot make the folder {path}: {parent} is not a folder")
            break
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".glaam-probe.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write to {path}: {_reason(exc)}") from None
    return path


def output_file(path: str | os.PathLike) -> Path:
    """Check that the file ``path`` can be written (its folder made as :func:`output_folder`).

    Raises :class:`~glaam.errors.OutputError` when ``path`` is a folder or
    its folder is unusable.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    if path.exists() and not path.is_file():
        raise OutputError(f"cannot write {path}: it exists and is not a regular file")
    output_folder(path.parent)
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary name keeps ``path``'s extension (or ``suffix``) so that
    writers choosing a format by extension (OpenCV, matplotlib) still work.
    On an exception the temporary file is removed and ``path`` is untouched;
    an :class:`OSError` (full disk, a folder in the way) comes out as
    :class:`~glaam.errors.OutputError` naming ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix or path.suffix, dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_reason(exc)}") from None
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {_reason(exc)}") from exc
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
