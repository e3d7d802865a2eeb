"""Output paths, checked before any work starts (so a rollout or a training run never ends in an
unwritable ``--out``), and atomic file writes (a temporary file in the same directory, then a rename,
so a crash or a SIGKILL never leaves a truncated file under the final name)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from coop_envs.errors import CoopEnvsError


def _check_writable_dir(directory: Path, option: str) -> None:
    """Create ``directory`` (and parents) and check that a file can be written in it."""
    if directory.exists() and not directory.is_dir():
        raise CoopEnvsError(f"{option}: expected a directory, got the file {str(directory)!r}")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        raise CoopEnvsError(f"{option}: cannot write into {str(directory)!r}: {exc.strerror or exc}") from exc


def output_dir(path: str | Path, option: str = "--out") -> Path:
    """The output directory ``path``, created and checked writable."""
    out = Path(path)
    _check_writable_dir(out, option)
    return out


def output_file(path: str | Path, option: str = "--out") -> Path:
    """The output file ``path``: not a directory; its directory created and checked writable."""
    out = Path(path)
    if out.is_dir():
        raise CoopEnvsError(f"{option}: expected a file name, got the directory {str(path)!r}")
    _check_writable_dir(out.parent, option)
    return out


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) to write to; on success it is fsynced and renamed
    onto ``path`` (atomic on POSIX), on any error removed, ``path`` left untouched."""
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)  # mkstemp's 0600 -> the mode a plain open() would give
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
