"""The single-scenario driver (and the metrics of a saved run) compiled ahead of time, when the
package is built.

numba compiles the driver (:func:`~.driver.run_chunk_single`, every piece of the loop inlined)
in about 13 s on this project's 2-core machine: most of a first run, against one 12.6-s run of
a straightforward per-step Pinocchio loop. The driver is the same machine code for every robot
and every composition (the robot's dynamics and the components are called by address), so it
can be compiled once, with the package: the wheel's build hook (``hatch_build.py``) calls
:func:`build`, which compiles it with ``numba.pycc`` into the extension module ``_aot_driver``
beside this file, for the build machine's CPU, with a fingerprint of what it was compiled from.
The controller stepped from Python (:func:`.driver.control_sample`, what the reference engine
runs sample by sample), the metrics of a saved run (:func:`.accumulate.update`, which
``compare`` folds each run's series through) and the reference's sampling (:mod:`.profiles`)
go with it.

:func:`load` takes it only if that fingerprint is this installation's: the same kernel sources
(a hash of this folder's ``.py`` files), numba, llvmlite, NumPy, Python and the CPU model (a
wheel built on another CPU may use instructions this one lacks). The compiled driver
calls the components' machine code with numba's calling convention, so a driver built by
another numba is never called. Otherwise (an editable checkout whose kernels changed, a numba
upgraded after the install, a build without a compiler), the driver is compiled on first use as
before, and the terminal says so (:mod:`.compiling`). ``ISM_ROBOT_AOT=0`` refuses it (the tests
compare both).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import platform
import sys
from pathlib import Path

MODULE = "_aot_driver"
FOLDER = Path(__file__).resolve().parent
EXPORTS = {"run_chunk_single": ("driver", "_run_chunk", "DRIVER_SIGNATURE"),
           "control_sample": ("driver", "_control_sample", "CONTROL_SIGNATURE"),
           "update": ("accumulate", "update", "UPDATE_SIGNATURE"),
           "trapezoid": ("profiles", "_trapezoid", "TRAPEZOID_SIGNATURE")}
"""What is compiled ahead of time: name -> (module of this package, function, its signature)."""


def fingerprint() -> dict:
    """What a compiled driver must have been built from to be called here."""
    import llvmlite
    import llvmlite.binding
    import numba
    import numpy

    digest = hashlib.sha256()
    for path in sorted(FOLDER.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return {"kernels_sha256": digest.hexdigest(), "numba": numba.__version__, "llvmlite": llvmlite.__version__,
            "numpy": numpy.__version__, "python": sys.version.split()[0], "machine": platform.machine(),
            "cpu": llvmlite.binding.get_host_cpu_name()}  # built for this CPU's instructions (pycc's "host")


_WHY: dict[str, str] = {}  # name -> why its compiled build was not taken (for messages and tests)


def load(name: str):
    """The ahead-of-time compiled ``name`` (:data:`EXPORTS`), or ``None`` if there is none that
    fits this installation (:func:`why_not` says why)."""
    _WHY.pop(name, None)
    if os.environ.get("ISM_ROBOT_AOT", "1") == "0":
        _WHY[name] = "ISM_ROBOT_AOT=0"
        return None
    stamp = FOLDER / f"{MODULE}.json"
    try:
        built = json.loads(stamp.read_text())
    except (OSError, ValueError):
        _WHY[name] = "no driver was compiled with the package"
        return None
    here = fingerprint()
    changed = sorted(key for key in here if built.get(key) != here[key])
    if changed:
        _WHY[name] = f"the driver compiled with the package is for other {', '.join(changed)}"
        return None
    try:
        module = importlib.import_module(f"{__package__}.{MODULE}")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        _WHY[name] = f"the driver compiled with the package does not load ({exc})"
        return None


def why_not(name: str = "run_chunk_single") -> str | None:
    """Why the last :func:`load` of ``name`` returned ``None`` (``None`` if it did not)."""
    return _WHY.get(name)


def build(out: Path) -> list[Path]:
    """Compile :data:`EXPORTS` into ``out/_aot_driver.<ext>`` with its fingerprint
    ``out/_aot_driver.json`` (the build hook's work; ``out`` is this folder for an editable
    install). Returns the files written."""
    from numba.pycc import CC

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cc = CC(MODULE)
    cc.output_dir = str(out)
    cc.target_cpu = "host"  # the wheel is built where it is installed (pip install .)
    for name, (module, function, signature) in EXPORTS.items():
        source = importlib.import_module(f"{__package__}.{module}")
        function = getattr(source, function)
        cc.export(name, getattr(source, signature))(getattr(function, "py_func", function))
    with _releasing_the_gil():
        cc.compile()
    library = next(out.glob(f"{MODULE}*.so"), None) or next(out.glob(f"{MODULE}*.pyd"))
    if not releases_the_gil(library):  # another numba's pycc: the run's helper thread would wait
        library.unlink()
        raise RuntimeError("numba.pycc compiled a driver that holds the GIL")
    stamp = out / f"{MODULE}.json"
    stamp.write_text(json.dumps(fingerprint(), indent=1) + "\n")
    return [library, stamp]



@contextlib.contextmanager
def _releasing_the_gil():
    """While :mod:`numba.pycc` compiles, its exports' Python wrappers release the GIL around the
    call, as ``nogil=True`` does for numba's own: the run's helper thread draws the next chunk's
    reference and noise while the driver runs (:func:`ism_robot.engine.drive.advance`); with the
    GIL held the two ran one after the other (0.23 s a paper run instead of 0.16 s, measured).
    pycc makes its compile flags with ``Flags()`` and sets no ``release_gil``; it is set here, on
    a subclass, for this compile only. :func:`releases_the_gil` checks the result."""
    from numba.pycc import compiler

    plain = compiler.Flags

    class ReleasingFlags(plain):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    compiler.Flags = ReleasingFlags
    try:
        yield
    finally:
        compiler.Flags = plain


def releases_the_gil(library: Path) -> bool:
    """Whether the compiled module at ``library`` calls ``PyEval_SaveThread`` (the GIL's release
    that :func:`_releasing_the_gil` asks for; no other code of the module does)."""
    return b"PyEval_SaveThread" in Path(library).read_bytes()
