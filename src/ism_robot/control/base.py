"""The strategy interface, the per-step diagnostics every strategy fills in, and the registry.

A strategy (Gymnasium-style registry, Pinocchio-style Model/Data split) holds parameters only.
Everything that changes during a run lives in the state object it creates with
:meth:`Strategy.new_state`; :meth:`Strategy.start` initialises it at t0 and
:meth:`Strategy.compute` maps one sampled measurement to the torque held over the next interval.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import inspect
import os
import sys
import threading
import types
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..errors import InputError, shown

if TYPE_CHECKING:
    from ..setup import Setup

MODE_DEC = 1  # Mode 1, decentralized (flag +1 in the paper's Fig. 2)
MODE_CEN = 2  # Mode 2, centralized (flag -1)


@dataclass
class StepInfo:
    """What a strategy reports about its last computed sample (shape (n,) arrays).

    Attributes
    ----------
    mode
        Active mode: 1 (decentralized) or 2 (centralized).
    scale
        Error-coordinate scale of the active mode (Kr in Mode 1, motor side; ones in Mode 2), so
        that the mode's error model reads scale * (ddq_ref - ddq) = v + h.
    v, sigma, Sigma, h_hat
        Auxiliary input, sliding variable, integral sliding variable and perturbation estimate,
        in the active mode's coordinates.
    p_sw, threshold
        Switching index and the threshold it is compared with (NaN without a switching block).
    h_hat_dec, h_hat_cen
        With both ISM loops running (``switching.estimators = "both"``), each loop's estimate,
        whichever is active; ``None`` otherwise.
    """

    n: int
    mode: int = MODE_DEC
    scale: np.ndarray = field(init=False)
    v: np.ndarray = field(init=False)
    sigma: np.ndarray = field(init=False)
    Sigma: np.ndarray = field(init=False)
    h_hat: np.ndarray = field(init=False)
    p_sw: float = float("nan")
    threshold: float = float("nan")
    h_hat_dec: np.ndarray | None = None
    h_hat_cen: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.scale = np.ones(self.n)
        self.v, self.sigma, self.Sigma, self.h_hat = (np.zeros(self.n) for _ in range(4))


class Strategy(ABC):
    """A control strategy: parameters here, run-time state in :meth:`new_state`'s object."""

    name: ClassVar[str] = ""
    """Registry name (``ism-robot run --strategy NAME``)."""
    modes: ClassVar[tuple[int, ...]] = ()
    """Modes the strategy may use (1, 2 or both)."""

    @classmethod
    @abstractmethod
    def from_setup(cls, setup: "Setup") -> "Strategy":
        """Build the strategy from a scenario's setup (gains, robot, controller model)."""

    @abstractmethod
    def new_state(self):
        """A fresh state object; it has an ``info`` attribute of type :class:`StepInfo`."""

    @abstractmethod
    def start(self, state, t: float, q: np.ndarray, dq: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray) -> None:
        """Initialise ``state`` at t0 from the first measurement and reference."""

    @abstractmethod
    def compute(
        self,
        state,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        q_ref: np.ndarray,
        dq_ref: np.ndarray,
        ddq_ref: np.ndarray | None = None,
    ) -> np.ndarray:
        """Joint torque, shape (n,), to hold over the next sample interval; updates ``state``.

        Parameters
        ----------
        state
            From :meth:`new_state`, started with :meth:`start`.
        t
            Sample time, s.
        q, dq
            Measured joint positions and velocities, shape (n,).
        q_ref, dq_ref
            Reference positions and velocities, shape (n,).
        ddq_ref
            Reference acceleration, shape (n,), for laws with a feed-forward (computed torque);
            ``None`` when the caller has none. Passed by keyword. A strategy whose ``compute``
            has no ``ddq_ref`` parameter (written before it existed) is called without it
            (:func:`takes_ddq_ref`).
        """


def takes_ddq_ref(strategy: Strategy) -> bool:
    """Whether ``strategy.compute`` accepts ``ddq_ref`` by keyword (a parameter of that name or
    ``**kwargs``); a strategy written before the argument existed does not, and is called without it.

    Inspected once per run by the callers, not per sample.
    """
    try:
        parameters = inspect.signature(strategy.compute).parameters.values()
    except (TypeError, ValueError):  # no signature to read (a builtin, say): the original interface
        return False
    return any(p.kind is p.VAR_KEYWORD or (p.name == "ddq_ref" and p.kind is not p.POSITIONAL_ONLY)
               for p in parameters)


def component_parameters(kind: str, function, values) -> tuple[float, ...]:
    """A plug-in component's parameters as floats, in order.

    Raises
    ------
    InputError
        Naming the component (``kind`` and its function), if they are not numbers.
    """
    try:
        return tuple(float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise InputError(f"the {kind} '{getattr(function, '__name__', function)}': its parameters must be numbers, "
                         f"got {values!r}") from exc


class Registry(dict):
    """Components of one kind by name (laws, filters, indices, rules), each a factory the scenario
    key naming it builds from. Names are lowercase; registering a name again replaces its
    factory (a notebook may redefine its component)."""

    def __init__(self, kind: str, factories: dict) -> None:
        super().__init__(factories)
        self.kind = kind

    def register(self, name: str, factory) -> None:
        """Make ``factory`` available under ``name``."""
        if not name or name != name.lower():
            raise ValueError(f"{self.kind} name {name!r} must be non-empty and lowercase")
        self[name] = factory

    def factory(self, name, *, key: str):
        """The factory registered as ``name`` (case-insensitive).

        Raises
        ------
        InputError
            Naming the scenario ``key``, if no component of this kind has that name.
        """
        found = self.get(str(name).lower())
        if found is None:
            raise InputError(f"scenario key '{key}': unknown {self.kind} '{name}'; available: "
                             f"{', '.join(sorted(self))} (a plug-in's: load the file that registers it with --import "
                             "FILE)")
        kind = self.kind

        def make(*args, **kwargs):
            """The component ``found`` makes; a factory that raises, or makes no component (an
            object with its compiled ``function``), is named in one line: it is a plug-in's own
            code, and the user's to mend."""
            try:
                made = found(*args, **kwargs)
            except InputError:
                raise
            except (Exception, SystemExit) as exc:  # whatever the plug-in raises (or an exit)
                raise InputError(f"scenario key '{key}': the {kind} '{name}' could not be made: its factory "
                                 f"{getattr(found, '__qualname__', found)!s:.80} raised {type(exc).__name__}: "
                                 f"{shown(str(exc))}") from exc
            if not hasattr(made, "function"):
                raise InputError(f"scenario key '{key}': the factory of the {kind} '{name}' returned {shown(made)} "
                                 f"({type(made).__name__}), not a component (an object with its compiled 'function')")
            return made

        make.__wrapped__ = found
        return make


_REGISTRY: dict[str, type[Strategy]] = {}

ENTRY_POINT_GROUP = "ism_robot.strategies"
"""Entry-point group of strategy plug-ins: ``name = "package.module:StrategyClass"`` or
``name = "package.module"`` (a module whose :func:`register` calls register its strategies)."""

# Entry point name -> why it was skipped; None until the group is loaded (lazily, once).
_PLUGIN_ERRORS: dict[str, str] | None = None
_LOADING: dict[str, str] | None = None  # the same while the group is being loaded
# Plug-in loading and file imports may run on several threads of a Dask worker at once; a second
# load of one class would fail as a duplicate name. Re-entrant: a plug-in may list strategies.
_LOCK = threading.RLock()


class PluginWarning(UserWarning):
    """A strategy plug-in (entry point) was skipped; the message names it and its distribution."""


def register(cls: type[Strategy]) -> type[Strategy]:
    """Class decorator: make a strategy available by its ``name`` to the CLI and config files."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    if cls.name != cls.name.lower():  # names are looked up lowercased: another would be unreachable
        raise ValueError(f"strategy name {cls.name!r} of {cls.__name__} must be lowercase")
    known = _REGISTRY.get(cls.name)
    # The same class defined again (a notebook cell run twice: same module, same qualified name)
    # replaces it; another class cannot take a registered name.
    redefined = known is not None and (known.__module__, known.__qualname__) == (cls.__module__, cls.__qualname__)
    if known is not None and known is not cls and not redefined:
        raise ValueError(f"strategy name '{cls.name}' is already registered by {known.__name__}")
    _REGISTRY[cls.name] = cls
    return cls


def _load_entry_point(ep) -> None:
    """Register what one entry point of :data:`ENTRY_POINT_GROUP` names; raises on a bad one."""
    target = ep.load()
    if isinstance(target, types.ModuleType):
        return  # importing it ran its @register calls
    if not (isinstance(target, type) and issubclass(target, Strategy)):
        raise TypeError(f"it names {target!r}, which is neither a Strategy subclass nor a module")
    if inspect.isabstract(target):
        missing = sorted(target.__abstractmethods__)
        raise TypeError(f"{target.__qualname__} is abstract (it does not implement {', '.join(missing)})")
    if target.name != ep.name:
        # The entry point name is what users type; a class answering to another name would be unreachable.
        raise ValueError(f"its class {target.__qualname__} has name {target.name!r}; the entry point name must "
                         "equal the class's name attribute")
    if _REGISTRY.get(target.name) is not target:
        register(target)


def _load_plugins() -> dict[str, str]:
    """Load the installed strategy plug-ins once; entry point name -> why it was skipped."""
    global _PLUGIN_ERRORS, _LOADING
    if _PLUGIN_ERRORS is not None:
        return _PLUGIN_ERRORS
    with _LOCK:
        if _PLUGIN_ERRORS is not None:  # loaded by another thread meanwhile
            return _PLUGIN_ERRORS
        if _LOADING is not None:  # re-entered by a plug-in being loaded (this thread holds the lock)
            return _LOADING
        _LOADING = errors = {}
        try:
            for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
                try:
                    _load_entry_point(ep)
                except Exception as exc:  # a plug-in's import can raise anything; it must not break the others
                    dist = getattr(ep, "dist", None)
                    where = f"distribution '{dist.name}'" if dist is not None else "an unknown distribution"
                    errors.setdefault(ep.name.lower(), f"strategy plug-in '{ep.name}' = '{ep.value}' of {where} "
                                                       f"cannot be loaded: {type(exc).__name__}: {exc}")
        finally:
            # Published only when complete: other threads read it without the lock.
            _PLUGIN_ERRORS, _LOADING = errors, None
        return errors


def available() -> list[str]:
    """Registered strategy names, the installed plug-ins' included.

    A plug-in that cannot be loaded is left out with a :class:`PluginWarning` naming it.
    """
    errors = _load_plugins()
    for message in errors.values():
        warnings.warn(f"{message} (skipped)", PluginWarning, stacklevel=2)
    return sorted(_REGISTRY)


def strategy_class(name: str) -> type[Strategy]:
    """The registered strategy class for ``name`` (case-insensitive).

    The installed plug-ins (entry points of :data:`ENTRY_POINT_GROUP`) are loaded the first time a
    name is not among the registered ones.

    Raises
    ------
    InputError
        If no strategy has that name, or the plug-in of that name cannot be loaded (the message
        names the entry point and its distribution).
    """
    key = str(name).lower()
    if key not in _REGISTRY:
        errors = _load_plugins()
        if key in errors and key not in _REGISTRY:
            raise InputError(errors[key])
        if key not in _REGISTRY:
            raise InputError(f"unknown strategy '{shown(str(name))}'; available: {', '.join(available())} "
                             "(a plug-in's: load the file that registers it with --import FILE, or install its "
                             "package)")
    return _REGISTRY[key]


def _file_module(path: Path, option: str) -> tuple[str, bool]:
    """The module name of the .py file ``path`` (its stem), and whether importing that name loads the file.

    Raises
    ------
    InputError
        If the file does not exist or is no .py file, or its name is taken by another module.
    """
    if path.suffix != ".py":
        raise InputError(f"{option}: cannot import {path}: a file to import must end in .py")
    if not path.is_file():
        raise InputError(f"{option}: cannot import {path}: no such file")
    name = path.stem
    if not name.isidentifier():
        raise InputError(f"{option}: cannot import {path}: '{name}' is not a module name (a Python identifier)")
    found = sys.modules.get(name)
    if found is None:
        found = importlib.util.find_spec(name)  # a top-level name: this imports nothing
    if found is None:
        return name, False
    origin = getattr(found, "__file__", None) or getattr(found, "origin", None)
    # One file, one module: the same file under two names would register its strategies twice.
    if origin and Path(origin).resolve() == path:
        return name, True
    raise InputError(f"{option}: cannot import {path}: its module name '{name}' is taken by "
                     f"{origin or 'an importable module of that name'}; rename the file")


def _exec_file(name: str, path: Path) -> None:
    """Run the file ``path`` as the new module ``name``."""
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # before it runs, as an import does (dataclasses, pickle look it up)
    try:
        module_spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


def import_strategy_modules(specs, *, option: str = "--import", folder: Path | None = None) -> list[str]:
    """Import the modules that define (and :func:`register`) a user's strategies.

    Parameters
    ----------
    specs
        Dotted module names (imported from ``sys.path``) or paths to ``.py`` files (a spec ending
        in ``.py`` or holding a path separator); a file is imported as the module named by its stem.
        Importing one twice does nothing.
    option
        Where the specs come from, for the messages (``--import``, a campaign key).
    folder
        Folder that a relative file path is relative to (default: the working directory).

    Returns
    -------
    list of str
        The specs with file paths made absolute, as another process (a Dask worker) can import them.

    Raises
    ------
    InputError
        Naming the module, if it cannot be found or raises while it is imported.
    """
    done = []
    for spec in specs:
        text = str(spec).strip()
        if not text:
            raise InputError(f"{option}: empty module name")
        with _LOCK:
            if text.endswith(".py") or "/" in text or os.sep in text:
                path = Path(text).expanduser()
                path = (Path(folder) / path if folder is not None and not path.is_absolute() else path).resolve()
                name, by_name = _file_module(path, option)
                what = str(path)
            else:
                name, by_name, what = text, True, text
            try:
                if by_name:
                    importlib.import_module(name)
                else:
                    _exec_file(name, path)
            except SystemExit as exc:  # sys.exit() in a module's top level: not ours to exit with
                raise InputError(f"{option}: module '{what}' called sys.exit({exc.code!r}) while being imported") \
                    from exc
            except Exception as exc:  # whatever the module's own code raises (ImportError, SyntaxError, ...)
                hint = ""
                if isinstance(exc, ModuleNotFoundError) and exc.name and (text + ".").startswith(exc.name + "."):
                    hint = "; is its folder on PYTHONPATH? (or give the path of a .py file)"
                raise InputError(f"{option}: cannot import module '{what}' ({type(exc).__name__}: {exc}){hint}") \
                    from exc
        done.append(what)
    return done
