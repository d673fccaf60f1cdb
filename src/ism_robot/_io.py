"""File I/O shared by the package: atomic output (temporary file, then rename), TOML input."""

from __future__ import annotations

import contextlib
import os
import tempfile
import tomllib
from pathlib import Path
from typing import IO, Iterator

from .errors import InputError


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path`` that replaces ``path`` only on success.

    Parameters
    ----------
    path
        Final file name. Its folder must exist.
    mode
        ``"w"`` (text) or ``"wb"`` (binary).

    Notes
    -----
    If the body raises, the temporary file is removed and ``path`` is left as it was, so a failed
    run never leaves a half-written result behind.
    """
    target = Path(path)
    if not target.parent.is_dir():
        raise InputError(f"output folder does not exist: {target.parent}")
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a result is an ordinary file
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def read_toml(path: str | os.PathLike, what: str) -> dict:
    """Parse a TOML file; a missing or malformed file is an ``InputError`` naming it.

    Parameters
    ----------
    path
        The file.
    what
        What the file is, for the message (``"scenario file"``, ``"robot data file"``).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} does not exist: {path}")
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} {path} is not valid TOML: {exc}") from exc
