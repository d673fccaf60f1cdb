"""numba's on-disk cache, keyed on the whole compiled layer.

numba stamps a cached function with the hash of its own source file only. The driver inlines the
pieces of other files (:mod:`.pieces`, :mod:`.chain`, :mod:`.accumulate`), so after an edit of
``pieces.py`` it would load a driver compiled from the old pieces. For the functions of this
layer the stamp is therefore the hash of every module of the layer: editing any of them
invalidates them all; a compiled function elsewhere in the package (which may inline the
layer's pieces, as :mod:`ism_robot.metrics` does) is stamped by that hash and its own file's.
(An installed release is unaffected either way: an upgrade replaces every file.) This uses
numba's cache-locator classes, which are internal; if they are not there, numba's own stamps
stay in force.

Cached machine code is code: whoever can write a cache folder can make the next run execute
what they wrote (numba unpickles its ``.nbi`` index and ``.nbc`` data files). So:

- every cache folder of ours (numba's for the package's functions, and the generated code's,
  :func:`generated_folder`) must be a real folder owned by the user, and is made private (mode
  0700): one owned by anyone else is refused with one line (:func:`private_folder`);
- a generated module (:func:`import_generated`) is run from its source as generated, compared
  byte for byte with the file on disk: a file that differs (damaged, edited) is written again
  with a one-line note, and no ``.pyc`` of it is ever read (none is written);
- every ``.nbi`` and ``.nbc`` file of our functions is written with an HMAC-SHA256 of its bytes,
  keyed by a secret of the user's (:func:`signing_key`, mode 0600 in the generated-code folder),
  and checked before a byte of it is unpickled: an entry that fails (tampered, planted, damaged,
  truncated) is not loaded but compiled again and rewritten, with a one-line note on stderr.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import importlib.util
import io
import os
import pickle
import stat
import sys
import tempfile
import threading
from pathlib import Path

from ..errors import InputError

HERE = Path(__file__).resolve().parent
PACKAGE = HERE.parent
SIGNED_MAGIC = b"ism_robot signed cache v2\n"  # then the key's id (8 bytes), its HMAC (32), numba's own bytes
KEY_ID_BYTES = 8
EARLIER_MAGICS = (b"ism_robot signed cache v1\n",)  # files of earlier versions: written again, no note
KEY_NAME = ".signing-key"
_SIGNED_PATHS: set[str] = set()  # cache folders of our functions: their files are signed
_LOCK = threading.Lock()


def private_folder(path: Path, *, root: Path | None = None, follow_root: bool = True) -> Path:
    """``path`` created if missing (mode 0700) and checked to be the user's alone.

    Every folder from ``root`` (default: ``path`` itself) down to ``path`` must be a folder (not
    a symbolic link, except ``root`` itself if ``follow_root``: a folder the user named) owned
    by this user; one with permissions for group or others is made 0700 (it is ours to change).

    Raises
    ------
    InputError
        Naming the folder, if it is not a folder, is owned by another user (who may have planted
        code there), or cannot be created or made private.
    """
    path = Path(path)
    root = Path(root) if root is not None else path
    if root != path and root not in path.parents:
        raise ValueError(f"{root} is not above {path}")
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the cache folder {path}: {exc.strerror or exc}") from exc
    chain = [path, *[p for p in path.parents if p == root or root in p.parents]]
    for folder in reversed(chain):
        info = os.stat(folder) if folder == root and follow_root else os.lstat(folder)
        check_private(folder, info)
    return path


def check_private(folder: Path, info: os.stat_result, *, uid: int | None = None) -> None:
    """Refuse ``folder`` (its ``os.lstat``: ``info``) unless it is a folder of user ``uid``
    (default: this process's); make it 0700 if it allows group or others anything.

    Raises
    ------
    InputError
        Naming the folder and its owner or kind.
    """
    uid = os.getuid() if uid is None else uid
    if not stat.S_ISDIR(info.st_mode):
        kind = "a symbolic link" if stat.S_ISLNK(info.st_mode) else "not a folder"
        raise InputError(f"cache folder {folder} is {kind}: refused (it may lead to code of someone else); "
                         "remove it or set ISM_ROBOT_CACHE_DIR / NUMBA_CACHE_DIR to a folder of yours")
    if info.st_uid != uid:
        raise InputError(f"cache folder {folder} is owned by uid {info.st_uid}, not by you (uid {uid}): refused, "
                         "its owner could plant code that a run would execute; remove it or set "
                         "ISM_ROBOT_CACHE_DIR / NUMBA_CACHE_DIR to a folder of yours")
    if stat.S_IMODE(info.st_mode) & 0o077:
        try:
            os.chmod(folder, 0o700)
        except OSError as exc:
            raise InputError(f"cache folder {folder} has mode {stat.S_IMODE(info.st_mode):o} and cannot be made "
                             f"private ({exc.strerror or exc}): refused") from exc


def check_configured_folders() -> None:
    """Refuse a cache folder the user configured (``ISM_ROBOT_CACHE_DIR``, ``NUMBA_CACHE_DIR``)
    that is a file: numba would silently cache nothing (every run compiling again) and say why
    nowhere.

    Raises
    ------
    InputError
        Naming the variable and its value.
    """
    for variable in ("ISM_ROBOT_CACHE_DIR", "NUMBA_CACHE_DIR"):
        value = os.environ.get(variable)
        if value and os.path.exists(value) and not os.path.isdir(value):
            raise InputError(f"{variable}={value} cannot be the cache folder: a file, not a folder")


def generated_folder() -> Path:
    """Where generated modules (and the signing key) live, checked private (:func:`private_folder`).

    ``$ISM_ROBOT_CACHE_DIR`` (refused, never replaced, if it cannot be a folder); else
    ``$XDG_CACHE_HOME`` or ``~/.cache``, under ``ism_robot/generated``; else, if that cannot be
    created, ``ism_robot-UID/generated`` in the temporary folder, which must then be this user's
    too (another user may have created it first).

    Raises
    ------
    InputError
        If the folder chosen is not the user's alone, naming it.
    """
    configured = os.environ.get("ISM_ROBOT_CACHE_DIR")
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ism_robot"
    shared = Path(tempfile.gettempdir()) / f"ism_robot-{os.getuid()}"
    # (folder, the top of what must be ours, whether that top may be a link the user made)
    candidates = [(Path(configured), Path(configured), True)] if configured else [(home / "generated", home, True)]
    candidates.append((shared / "generated", shared, False))  # anyone may have made it first: no link followed
    for folder, root, follow in candidates:
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            if configured:  # the user's own choice: said, not replaced by another folder (the review)
                check_configured_folders()  # a file in its place
                raise InputError(f"ISM_ROBOT_CACHE_DIR={configured} cannot be the cache folder: "
                                 f"{exc.strerror or exc}") from exc
            continue  # cannot be made here: the next candidate
        return private_folder(folder, root=root, follow_root=follow)
    raise InputError(f"no folder for the generated code can be created (tried {', '.join(str(c[0]) for c in candidates)})")


def import_generated(name: str, source: str, *, context=None):
    """Import generated ``source`` as module ``name`` from ``name.py`` in :func:`generated_folder`.

    The file is written (atomically: a temporary file, then a rename) unless it holds exactly
    ``source``; one that holds anything else (damaged, truncated, edited) is written again,
    with a one-line note on stderr. The module runs the code compiled from ``source`` itself,
    never a ``.pyc`` (which nothing would check), inside ``context`` (numba compiles it there,
    or loads its signed cache beside the file, which it finds by the file's path).

    Raises
    ------
    InputError
        If the file cannot be read or written (a folder in its place, say), naming it.
    """
    path = generated_folder() / f"{name}.py"
    wanted = source.encode()
    try:
        found = path.read_bytes()
    except FileNotFoundError:
        found = None
    except OSError as exc:
        raise InputError(f"cannot read the generated module {path}: {exc.strerror or exc}; remove it") from exc
    if found != wanted:
        if found is not None:
            print(f"ism-robot: note: generated module {path} is not the code it was generated as (damaged or "
                  "edited); writing it again", file=sys.stderr)
        temporary = path.with_name(f".{name}.{os.getpid()}.tmp")
        try:
            temporary.write_bytes(wanted)
            os.replace(temporary, path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                temporary.unlink()
            raise InputError(f"cannot write the generated module {path}: {exc.strerror or exc}") from exc
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    code = compile(source, str(path), "exec", dont_inherit=True)  # numba's cache locates by this path
    sys.modules[name] = module  # numba's cache finds the module's globals by its name
    with context if context is not None else contextlib.nullcontext():
        exec(code, module.__dict__)
    return module


_KEY: bytes | None = None


def signing_key() -> bytes:
    """The user's secret for the cache's HMACs: 32 random bytes in :data:`KEY_NAME` of
    :func:`generated_folder`, created on first use (mode 0600).

    Raises
    ------
    InputError
        If the key file is not a regular file of this user's with mode 0600, or is damaged.
    """
    global _KEY
    with _LOCK:
        if _KEY is None:
            path = generated_folder() / KEY_NAME
            if not os.path.lexists(path):
                # Written whole, then linked into place (which fails if another process was first):
                # no process ever reads a key half written.
                temporary = path.with_name(f"{KEY_NAME}.{os.getpid()}.{threading.get_ident()}.tmp")
                fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
                try:
                    with os.fdopen(fd, "wb") as handle:
                        handle.write(os.urandom(32))
                    try:
                        os.link(temporary, path)
                    except FileExistsError:
                        pass
                finally:
                    os.unlink(temporary)
            try:
                fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
            except OSError as exc:
                raise InputError(f"cannot read the cache's signing key {path}: {exc.strerror or exc}") from exc
            with os.fdopen(fd, "rb") as handle:
                info = os.fstat(handle.fileno())
                key = handle.read()
            if not stat.S_ISREG(info.st_mode) or info.st_uid != os.getuid() or stat.S_IMODE(info.st_mode) & 0o077:
                raise InputError(f"the cache's signing key {path} is not a private file of yours (owner uid "
                                 f"{info.st_uid}, mode {stat.S_IMODE(info.st_mode):o}): refused; remove it")
            if len(key) != 32:
                raise InputError(f"the cache's signing key {path} is damaged ({len(key)} bytes); remove it")
            _KEY = key
        return _KEY


def key_id() -> bytes:
    """Which key signed a file (not the key: a hash of it), so that a file signed under another
    key (another ``ISM_ROBOT_CACHE_DIR`` beside the same numba cache) is told from a damaged one."""
    return hashlib.sha256(b"ism_robot key id\0" + signing_key()).digest()[:KEY_ID_BYTES]


def sign(payload: bytes) -> bytes:
    """``payload`` as a signed cache file holds it: :data:`SIGNED_MAGIC`, the key's id, its HMAC,
    itself."""
    return SIGNED_MAGIC + key_id() + hmac.new(signing_key(), payload, hashlib.sha256).digest() + payload


def verified(raw: bytes) -> tuple[bytes | None, str]:
    """The payload of a signed cache file's bytes ``raw`` and ``"ok"``; or ``None`` and why not:
    ``"other format"`` (a signed file of an earlier version), ``"other key"`` (signed by another
    key of this user's), ``"damaged"`` (anything else that fails the check: damaged, or not
    written by ism_robot)."""
    head = len(SIGNED_MAGIC)
    if raw.startswith(EARLIER_MAGICS):
        return None, "other format"
    if not raw.startswith(SIGNED_MAGIC) or len(raw) < head + KEY_ID_BYTES + 32:
        return None, "damaged"
    signer, mac = raw[head : head + KEY_ID_BYTES], raw[head + KEY_ID_BYTES : head + KEY_ID_BYTES + 32]
    payload = raw[head + KEY_ID_BYTES + 32 :]
    if not hmac.compare_digest(mac, hmac.new(signing_key(), payload, hashlib.sha256).digest()):
        return None, "other key" if signer != key_id() else "damaged"
    return payload, "ok"


_NOTED: set[str] = set()


def _note(path: str, why: str) -> None:
    """One line for a cache file that is not loaded and why, once a file (a file signed with
    another key of the user's: once a process, the others alike); none for a file of an older
    format, which is simply written again."""
    if path in _NOTED or why == "other format":  # (numba reads an index twice when it rebuilds its entry)
        return
    if why == "other key" and "other key" in _NOTED:
        return
    _NOTED.update((path, why))
    if why == "other key":
        said = (f"was signed with another cache key of yours (the key is {generated_folder() / KEY_NAME}, under "
                "ISM_ROBOT_CACHE_DIR, else XDG_CACHE_HOME or HOME, one of which changed beside the same numba "
                "cache); not loaded, compiling it again, and any other entry signed so, without a further note")
    else:
        said = "failed its integrity check (damaged, or not written by ism_robot); not loaded, compiling it again"
    print(f"ism-robot: note: cache entry {path} {said}", file=sys.stderr)


def package_stamp(folder: Path = HERE) -> str:
    """The hash of every module of the compiled layer (their bytes, in name order)."""
    digest = hashlib.sha256()
    for path in sorted(Path(folder).glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def install() -> bool:
    """Put the package-wide stamp in front of numba's locators; ``False`` if numba has none."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - a numba without the module
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    base_classes = getattr(impl, "_locator_classes", None)
    if not isinstance(base_classes, list) or any(getattr(c, "_ism_robot", False) for c in base_classes):
        return isinstance(base_classes, list)
    stamp = package_stamp()

    def package_locator(base):
        class Locator(base):
            _ism_robot = True

            def get_source_stamp(self):
                # A function of the layer: the layer's stamp. One elsewhere in the package (that
                # inlines the layer's pieces, as metrics.py does): its own file's stamp beside it.
                if self._ism_robot_generated:
                    # Named by its source's hash, and run only from that source (import_generated):
                    # the name is the stamp, so a file written again keeps its machine code.
                    return ("generated", Path(self._py_file).name)
                own = () if self._ism_robot_in_layer else super().get_source_stamp()
                return (stamp, own)

            @classmethod
            def from_function(cls, py_func, py_file):
                path = Path(py_file).resolve()
                generated = path.name.startswith("ism_robot_generated_")
                if PACKAGE not in path.parents and not generated:
                    return None
                locator = super().from_function(py_func, py_file)
                if locator is not None:
                    locator._ism_robot_in_layer = path.parent == HERE
                    locator._ism_robot_generated = generated
                    folder = Path(locator.get_cache_path())
                    private_folder(folder, root=_locator_root(base, folder))
                    _SIGNED_PATHS.add(str(folder))
                return locator

        Locator.__name__ = f"IsmRobot{base.__name__}"
        return Locator

    ours = [package_locator(c) for c in base_classes
            if c.__name__ in ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")]
    base_classes[:0] = ours
    caching.IndexDataCacheFile = _signed_cache_file(caching.IndexDataCacheFile)
    return True


def _locator_root(base, folder: Path) -> Path:
    """The top of the folders a numba locator chose that must be the user's: numba's configured
    or user-wide cache folder, or the in-tree ``__pycache__`` itself."""
    from numba.core import config

    if base.__name__ == "UserProvidedCacheLocator" and config.CACHE_DIR:
        root = Path(config.CACHE_DIR)
    elif base.__name__ == "UserWideCacheLocator":
        from numba.misc.appdirs import AppDirs

        root = Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    else:
        return folder
    return root if root == folder or root in folder.parents else folder


def _signed_cache_file(base):
    """numba's index-and-data cache file, signed and checked (:func:`sign`, :func:`verified`) in
    the cache folders of our functions; numba's own elsewhere. Our files have names of their
    own (``*.signed.nbi``, ``*.signed.N.nbc``), so unsigned files of earlier versions are not
    mistaken for damaged ones."""

    class SignedIndexDataCacheFile(base):
        def __init__(self, cache_path, filename_base, source_stamp):
            self._signed = str(cache_path) in _SIGNED_PATHS
            if self._signed:
                filename_base = f"{filename_base}.signed"
            super().__init__(cache_path, filename_base, source_stamp)

        def _read_verified(self, path: str) -> bytes | None:
            with open(path, "rb") as f:
                raw = f.read()
            payload, why = verified(raw)
            if payload is None:
                _note(path, why)
            return payload

        def _load_index(self):
            if not self._signed:
                return super()._load_index()
            try:
                payload = self._read_verified(self._index_path)
            except FileNotFoundError:
                return {}
            if payload is None:
                return {}
            stream = io.BytesIO(payload)
            version = pickle.load(stream)
            if version != self._version:
                return {}
            stamp, overloads = pickle.loads(stream.read())
            return overloads if stamp == self._source_stamp else {}

        def _save_index(self, overloads):
            if not self._signed:
                return super()._save_index(overloads)
            payload = pickle.dumps(self._version, protocol=-1) + self._dump((self._source_stamp, overloads))
            with self._open_for_write(self._index_path) as f:
                f.write(sign(payload))

        def _load_data(self, name):
            if not self._signed:
                return super()._load_data(name)
            payload = self._read_verified(self._data_path(name))
            return None if payload is None else pickle.loads(payload)

        def _save_data(self, name, data):
            if not self._signed:
                return super()._save_data(name, data)
            with self._open_for_write(self._data_path(name)) as f:
                f.write(sign(self._dump(data)))

    SignedIndexDataCacheFile.__name__ = f"Signed{base.__name__}"
    return SignedIndexDataCacheFile


INSTALLED = install()
