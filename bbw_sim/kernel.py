"""One model code, two ways to run it: plain Python, or compiled with numba.

The model functions of :mod:`bbw_sim.models` and :mod:`bbw_sim.trial` that a tick calls are
written once, as plain functions of floats, ints, bools, NamedTuples and tables (no
``None``, no dicts, no exceptions), and marked with :func:`kernel`.  Marking changes nothing:
the module keeps the plain Python function, which is what the real-time loop and every
per-tick caller run (a call into compiled code from Python costs a few microseconds of
argument conversion, more than most of these functions take).

:func:`compiled` returns the same function compiled by ``numba.njit(cache=True, nogil=True,
error_model="numpy")``: a copy of
its code whose global names of other kernels are bound to *their* compiled forms, so a
compiled function calls compiled functions all the way down.  A whole trial in simulated
time (:mod:`bbw_sim.trial.fastloop`) runs as one such call.  So ``bbw-sim trial``, the study
and the real-time loop step the same source, and a test holds the two forms to 1e-9
(tests/models/test_kernel.py).

``error_model="numpy"``: a float division by zero gives inf or nan (IEEE 754) instead of raising
ZeroDivisionError, so numba emits no test and branch before each division; a whole compiled trial
runs faster (see the docs' benchmarks) and every value is the same bit for bit (the test of the two
forms).  The kernels guard the divisions that can
meet a zero (a gap of zero, a lead car at rest) and the schema bounds the configuration's divisors;
were one still to divide by zero, the plain form would raise while the compiled form carried on with
inf or nan, and the test of the two forms would tell them apart.

Set ``BBW_SIM_JIT=0`` to run everything in plain Python (no numba needed); numba compiles a
kernel on its first use and caches the machine code (:func:`cache_dir`).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

#: name -> plain function of every kernel, in the order they were defined
_KERNELS: dict[str, Callable[..., Any]] = {}
#: name -> compiled dispatcher (made on first request)
_COMPILED: dict[str, Any] = {}
#: environment variable that turns compilation off ("0")
JIT_ENV = "BBW_SIM_JIT"
#: how compiled kernels treat a float division by zero: IEEE 754's inf/nan, no check (module docstring)
ERROR_MODEL = "numpy"


def kernel(fn: F) -> F:
    """Mark ``fn`` as model code a compiled trial may call; returns ``fn`` unchanged."""
    key = _key(fn)
    if key in _KERNELS and _KERNELS[key] is not fn:
        raise RuntimeError(f"two kernels named {key}")
    _KERNELS[key] = fn
    return fn


def _key(fn: Callable[..., Any]) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


def jit_enabled() -> bool:
    """True when numba is installed and not turned off by ``BBW_SIM_JIT=0``."""
    if os.environ.get(JIT_ENV, "1").strip() == "0":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def compiled(fn: F) -> F:
    """The numba-compiled form of kernel ``fn`` (its callees compiled too)."""
    key = _key(fn)
    if key not in _KERNELS:
        raise KeyError(f"{key} is not marked @kernel")
    if key not in _COMPILED:
        _compile_all()
    return _COMPILED[key]


def cache_dir() -> Path:
    """Where numba keeps the compiled kernels: one folder per version of the kernels' source (a hash
    of their files), so a changed or upgraded bbw-sim never loads machine code of another
    (``$XDG_CACHE_HOME/bbw-sim/numba/<hash>``; ``NUMBA_CACHE_DIR`` overrides it)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    h = hashlib.sha256()
    for path in sorted({inspect.getsourcefile(fn) or "" for fn in _KERNELS.values()} | {__file__}):  # and how
        h.update(path.encode() + b"\0" + Path(path).read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "bbw-sim" / "numba" / h.hexdigest()[:16]


def _compile_all() -> None:
    """Make a lazily compiling dispatcher for every kernel, each bound to the others'."""
    import numba

    if not os.environ.get("NUMBA_CACHE_DIR"):
        numba.config.CACHE_DIR = str(cache_dir())

    made: dict[str, Any] = {}
    copies: list[tuple[types.FunctionType, Callable[..., Any]]] = []
    for key, fn in _KERNELS.items():
        if key in _COMPILED:
            made[key] = _COMPILED[key]
            continue
        g = dict(fn.__globals__)
        copy = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
        copy.__qualname__, copy.__module__, copy.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
        # nogil: a thread closes the last trial meanwhile; error_model: see the module's docstring
        made[key] = numba.njit(cache=True, nogil=True, error_model=ERROR_MODEL)(copy)
        copies.append((copy, fn))
    # bind every global name that refers to a kernel (a function or a module attribute) to its compiled form
    by_fn = {id(_KERNELS[k]): made[k] for k in _KERNELS}
    for copy, _fn in copies:
        g = copy.__globals__
        for name, value in list(g.items()):
            if id(value) in by_fn:
                g[name] = by_fn[id(value)]
    _COMPILED.update(made)


def kernels() -> dict[str, Callable[..., Any]]:
    """Every kernel by its dotted name (for tests)."""
    return dict(_KERNELS)
