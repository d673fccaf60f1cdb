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
"""

from __future__ import annotations

import hashlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
PACKAGE = HERE.parent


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
                own = () if self._ism_robot_in_layer else super().get_source_stamp()
                return (stamp, own)

            @classmethod
            def from_function(cls, py_func, py_file):
                path = Path(py_file).resolve()
                if PACKAGE not in path.parents:
                    return None
                locator = super().from_function(py_func, py_file)
                if locator is not None:
                    locator._ism_robot_in_layer = path.parent == HERE
                return locator

        Locator.__name__ = f"IsmRobot{base.__name__}"
        return Locator

    ours = [package_locator(c) for c in base_classes
            if c.__name__ in ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")]
    base_classes[:0] = ours
    return True


INSTALLED = install()
