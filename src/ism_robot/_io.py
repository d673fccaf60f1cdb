"""File I/O shared by the package: atomic output (temporary file, then rename), TOML input."""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import signal
import tempfile
import threading
import tomllib
from pathlib import Path
from typing import IO, Iterator

from .errors import InputError, shown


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
    with atomic_path(path) as tmp:
        with open(tmp, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, keep_suffix: bool = False) -> Iterator[Path]:
    """A temporary file beside ``path`` (``.NAME.XXXX.tmp``), named for a writer that takes a
    name; on success it replaces ``path``, on failure it is removed.

    ``keep_suffix`` appends ``path``'s suffix (``.tmp.mp4``), for writers that pick the format
    from the name (imageio).
    """
    target = Path(path)
    if not target.parent.is_dir():
        raise InputError(f"output folder does not exist: {target.parent}")
    if target.is_dir():
        raise InputError(f"output path is a folder, not a file: {target}")
    try:
        suffix = ".tmp" + (target.suffix if keep_suffix else "")
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    except OSError as exc:
        raise InputError(f"cannot write {target}: {exc.strerror or exc}") from exc
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a result is an ordinary file
        _replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno in _WRITE_ERRNOS:
            raise InputError(f"could not write {target}: {exc.strerror or exc}; nothing was written") from exc
        raise


_final = {"output": False, "placed": False}
_HELD = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def final_output() -> Iterator[None]:
    """The file written inside is the command's last word: once it is in place, a Ctrl-C or
    SIGTERM finds the command done and is ignored (the rest is printing), never exit 130 beside a
    whole file. The signals are held over the rename itself, so none falls between the file's
    arrival and their being ignored; the caller puts the handlers back (``ism_robot.cli.main``)."""
    _final["output"] = True
    try:
        yield
    finally:
        _final["output"] = False


def final_output_placed(forget: bool = False) -> bool:
    """Whether a :func:`final_output` file was put in place (since the last ``forget=True``)."""
    placed = _final["placed"]
    if forget:
        _final["placed"] = False
    return placed


def _replace(tmp: str, target: Path) -> None:
    """``os.replace``; inside :func:`final_output` (main thread), with SIGINT and SIGTERM held
    over it and ignored once it is done."""
    if not _final["output"] or threading.current_thread() is not threading.main_thread():
        os.replace(tmp, target)
        return
    signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    try:
        os.replace(tmp, target)
        for number in _HELD:
            signal.signal(number, signal.SIG_IGN)
        _final["placed"] = True
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)  # a held signal, now ignored, is dropped


# What the file system, not the program, refuses: disk full, quota, file size limit, read-only, permissions.
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM}


def usable_name(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a :class:`~pathlib.Path`, or an ``InputError`` for a name no file can be at: a
    name too long for the file system, a loop of symbolic links, a link to nothing. (A missing
    file is left to the caller, who says whether it must exist.)"""
    path = Path(path)
    try:
        os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            raise InputError(f"{what} {shown(str(path))} is a symbolic link to nothing") from None
    except OSError as exc:
        if exc.errno in (errno.ENAMETOOLONG, errno.ELOOP):
            raise InputError(f"{what} {shown(str(path))}: {exc.strerror}") from None
    return path


def check_writable_file(path: str | os.PathLike) -> Path:
    """Refuse, before any work, an output file that cannot be written: a folder, or in a folder that is
    missing or not writable (probed by creating and removing a temporary file, which also catches
    read-only file systems and permissions that ``os.access`` misjudges)."""
    target = Path(path)
    if target.is_dir():
        raise InputError(f"output path is a folder, not a file: {target}")
    check_writable_folder(target.parent)
    return target


def check_writable_folder(folder: str | os.PathLike) -> Path:
    """Refuse a folder that is missing, not a folder, or in which a file cannot be created."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"output folder is a file, not a folder: {folder}")
    if not folder.is_dir():
        raise InputError(f"output folder does not exist: {folder}")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".ism-robot-probe.", suffix=".tmp")
    except OSError as exc:
        raise InputError(f"cannot write in folder {folder}: {exc.strerror or exc}") from exc
    os.close(fd)
    os.unlink(probe)
    return folder


@contextlib.contextmanager
def atomic_files(folder: str | os.PathLike) -> Iterator[Path]:
    """A temporary folder inside ``folder`` whose files all move into ``folder`` on success, or none do.

    ``folder`` may hold other files: they are left alone (a file of the same name as a new one is
    replaced by it). If the body raises, or a move fails, the files already moved in are removed
    again and the temporary folder goes, so a failed command never leaves a partial set.
    """
    folder = Path(folder)
    try:
        staging = Path(tempfile.mkdtemp(dir=folder, prefix=".ism-robot-", suffix=".tmp"))
    except OSError as exc:
        raise InputError(f"cannot write in folder {folder}: {exc.strerror or exc}") from exc
    moved: list[Path] = []
    try:
        yield staging
        for item in sorted(staging.iterdir()):
            final = folder / item.name
            if final.is_dir():
                raise InputError(f"output path is a folder, not a file: {final}")
            os.replace(item, final)
            moved.append(final)
    except BaseException as exc:
        for final in moved:
            with contextlib.suppress(OSError):
                os.unlink(final)
        if isinstance(exc, OSError) and exc.errno in _WRITE_ERRNOS:
            raise InputError(f"could not write into {folder}: {exc.strerror or exc}; nothing was written") from exc
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def regular_file(path, what: str) -> Path:
    """``path`` as a :class:`~pathlib.Path` if it is a regular file to read, else an ``InputError``
    saying what it is instead: missing, a folder, or something else (a FIFO would block the read,
    a device never end)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{what} does not exist: {path}")
    if path.is_dir():
        raise InputError(f"{what} {path} is a folder, not a file")
    if not path.is_file():
        raise InputError(f"{what} {path} is not a regular file")
    return path


def read_toml(path: str | os.PathLike, what: str) -> dict:
    """Parse a TOML file; a missing or malformed file is an ``InputError`` naming it.

    Parameters
    ----------
    path
        The file.
    what
        What the file is, for the message (``"scenario file"``, ``"robot data file"``).
    """
    path = regular_file(path, what)
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except RecursionError as exc:
        raise InputError(f"{what} {path} nests its arrays or tables too deeply to be read") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {path} is not UTF-8 text (byte {exc.start}): a TOML file must be UTF-8") from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} {path} is not valid TOML: {exc}") from exc
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror or exc}") from exc


NON_FINITE_KEY = "non_finite"  # the table of a JSON report that says which values were not numbers


def strict_json(payload: dict) -> str:
    """``payload`` as standard JSON: every float that is not finite (which ``json`` would write as
    ``Infinity`` or ``NaN``, which are not JSON) becomes ``null``, and the table
    :data:`NON_FINITE_KEY` names each by its path (``"a.b[2]"``) with what it was.

    Returns
    -------
    str
        The JSON text, indented by 2, with a final newline.
    """
    found: dict[str, str] = {}

    def clean(value, path: str):
        if isinstance(value, float) and not math.isfinite(value):
            found[path] = "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
            return None
        if isinstance(value, dict):
            return {key: clean(item, f"{path}.{key}" if path else str(key)) for key, item in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(item, f"{path}[{i}]") for i, item in enumerate(value)]
        return value

    cleaned = clean(payload, "")
    if found:
        cleaned[NON_FINITE_KEY] = {"why": "these values are not finite numbers, which JSON cannot hold; null here",
                                   "values": found}
    return json.dumps(cleaned, indent=2, allow_nan=False) + "\n"
