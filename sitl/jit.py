"""The numba-compiled functions of sitl, and the same functions run by the interpreter until their
machine code is ready.

Every per-period numeric of sitl is one Python function compiled with `@njit(cache=True)`
(sitl.kernels, frames, battery, flight.envelope, mav.fields, mav.snapshot, mav.wirespec). On a cold
numba cache, compiling them takes about 13 s; sitl-quad's live vehicle does not wait for that
(sitl.mav.coldstart): it runs each of them *interpreted* meanwhile, then switches to the machine code.

The interpreted form of a compiled function (`interpreted`) is its own Python function (numba's
`py_func`, the source as written), with the compiled functions and sitl modules it calls replaced
by their interpreted forms: the same source, the same operations in the same order, only run by
CPython instead of LLVM's machine code, so there is no second copy of any equation. The results
are the same to the bit (sin, cos, exp, log, sqrt and pow are the same libm calls), except for
math.hypot, which CPython computes with its own algorithm (within 1 ulp; only the ground speed of
the telemetry uses it). tests/test_jit.py pins the interpreted forms to the compiled ones: a
control period bit for bit, the vehicle's frames on the wire byte for byte.

`use_interpreted()` rebinds every name of a loaded sitl module that refers to a compiled function
to an `Interpreted` callable, `use_compiled()` binds them back: callers look the names up at
every call, so both take effect at the next call. Only sitl.mav.coldstart switches; every other
driver (lock-step, sitl-batch, fleets, tests) runs the compiled functions throughout.

One difference in semantics: Python's math raises where machine code gives inf or NaN
(math.sin(inf), math.sqrt(-1.0), a Python float divided by zero under numpy's error model). An
interpreted call that raises ArithmeticError or ValueError is run compiled instead, loading the
machine code from the cache or compiling it in this process (then, and only then, the caller
waits for the compiler). That call starts again from the same arguments: the compiled functions
write their output arguments only, never an input they read (step_one's `truth` may be `x`
itself, copied onto itself). Arrays follow numpy's rules in both forms; the interpreted call runs
under np.errstate(all="ignore"), as the compiled code raises no floating-point warnings.
"""

from __future__ import annotations

import importlib
import logging
import sys
import types

import numpy as np
from numba.core.dispatcher import Dispatcher

log = logging.getLogger(__name__)

PACKAGE = "sitl"
COMPILED_ONLY = ("sitl.mav.wirespec", "sitl.ulog.packer")
"""Modules whose functions are never interpreted: their uint8 byte arithmetic follows numba's
integer rules, which numpy 2's scalar rules do not (NEP 50: uint8 << 8 stays uint8). While the
vehicle runs interpreted, sitl.mav.server frames every stream through its stream function (their
reference, pinned byte for byte by tests/test_wirespec.py) instead, and sitl.mav.flightlog packs
with struct (its reference, pinned by tests/test_ulog.py)."""

_interpreted: dict[Dispatcher, types.FunctionType] = {}
_namespaces: dict[str, types.SimpleNamespace] = {}
_refused: set[str] = set()
_state = {"interpreting": False}


def _ours(value) -> bool:
    """A numba dispatcher of a function defined in this package."""
    return isinstance(value, Dispatcher) and value.py_func.__module__.partition(".")[0] == PACKAGE


def _interpretable(value) -> bool:
    return _ours(value) and value.py_func.__module__ not in COMPILED_ONLY


def _our_modules() -> list[types.ModuleType]:
    return [m for name, m in list(sys.modules.items())
            if m is not None and (name == PACKAGE or name.startswith(PACKAGE + "."))]


def _interpreted_value(value):
    """What an interpreted function sees for a global of its module."""
    if isinstance(value, Interpreted):
        return interpreted(value.dispatcher)
    if _interpretable(value):
        return interpreted(value)
    if isinstance(value, types.ModuleType) and value.__name__.startswith(PACKAGE + "."):
        return _namespace(value.__name__)
    return value


def _namespace(module_name: str) -> types.SimpleNamespace:
    """The globals of a module as its interpreted functions see them (built once)."""
    ns = _namespaces.get(module_name)
    if ns is None:
        ns = _namespaces[module_name] = types.SimpleNamespace()  # registered first: modules refer to each other
        for key, value in list(vars(sys.modules[module_name]).items()):
            setattr(ns, key, _interpreted_value(value))
    return ns


def interpreted(dispatcher: Dispatcher) -> types.FunctionType:
    """The compiled function `dispatcher` as a plain Python function (see the module's docstring)."""
    fn = _interpreted.get(dispatcher)
    if fn is None:
        py = dispatcher.py_func
        scope = _namespace(py.__module__).__dict__
        fn = _interpreted.get(dispatcher)  # building the namespace may have made it
        if fn is None:
            fn = types.FunctionType(py.__code__, scope, py.__name__, py.__defaults__, py.__closure__)
            fn.__kwdefaults__ = py.__kwdefaults__
            fn.__qualname__ = py.__qualname__
            _interpreted[dispatcher] = fn
    return fn


class Interpreted:
    """Calls the interpreted form of a compiled function; where the interpreter refuses a value
    (ArithmeticError, ValueError), the compiled function instead."""

    __slots__ = ("dispatcher", "fn", "name")

    def __init__(self, dispatcher: Dispatcher):
        self.dispatcher = dispatcher
        self.fn = interpreted(dispatcher)
        self.name = f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}"

    def __call__(self, *args, **kwargs):
        try:
            with np.errstate(all="ignore"):
                return self.fn(*args, **kwargs)
        except (ArithmeticError, ValueError) as exc:
            if self.name not in _refused:
                _refused.add(self.name)
                log.warning("interpreted %s refused a value (%s: %s); running it compiled (compiled now "
                            "if it is not cached yet)", self.name, type(exc).__name__, exc)
            return self.dispatcher(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<interpreted {self.name}>"


def dispatchers() -> dict[str, Dispatcher]:
    """Every compiled function of the package's loaded modules, by "module.qualname"."""
    found = {}
    for module in _our_modules():
        for value in list(vars(module).values()):
            d = value.dispatcher if isinstance(value, Interpreted) else value
            if _ours(d):
                found[f"{d.py_func.__module__}.{d.py_func.__qualname__}"] = d
    return found


def use_interpreted() -> None:
    """From the next call on, every compiled function of the loaded sitl modules runs interpreted."""
    wrappers: dict[Dispatcher, Interpreted] = {}
    for module in _our_modules():
        for key, value in list(vars(module).items()):
            if _interpretable(value):
                if value not in wrappers:
                    wrappers[value] = Interpreted(value)
                setattr(module, key, wrappers[value])
    _state["interpreting"] = True


def use_compiled() -> None:
    """From the next call on, every compiled function runs its machine code (the default)."""
    for module in _our_modules():
        for key, value in list(vars(module).items()):
            if isinstance(value, Interpreted):
                setattr(module, key, value.dispatcher)
    _state["interpreting"] = False


def interpreting() -> bool:
    return _state["interpreting"]


Signatures = list[tuple[str, str, list]]
"""(module, qualname, numba signatures) of compiled functions: what a process compiled, for
another to load (`load`); numba's types pickle."""


def signatures() -> Signatures:
    """The signatures each compiled function of the loaded modules has machine code for."""
    return [(d.py_func.__module__, d.py_func.__qualname__, list(d.signatures))
            for d in dispatchers().values() if d.signatures]


def load(sigs: Signatures) -> None:
    """Get machine code for these signatures: from numba's cache where another process put it
    there, else compiled here. Safe in a thread other than the one running interpreted code."""
    for module_name, qualname, types_ in sigs:
        value = vars(importlib.import_module(module_name)).get(qualname)
        d = value.dispatcher if isinstance(value, Interpreted) else value
        if not _ours(d):
            log.warning("no compiled function %s.%s to load (renamed?)", module_name, qualname)
            continue
        for sig in types_:
            d.compile(sig)
