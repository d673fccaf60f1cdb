"""Atomic file output: write a temporary file next to the target, then rename it."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator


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
        from .errors import InputError

        raise InputError(f"output folder does not exist: {target.parent}")
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
