"""MuJoCo's C functions, callable from numba-compiled loops.

The hot loops (the filter's distance queries, the lean stepper's physics
substeps) call a few MuJoCo functions hundreds of times per control step.
Through the Python bindings each call costs about a microsecond of overhead,
often more than MuJoCo's own work. Called from compiled code, the very same
C functions of the very library the bindings loaded, on the very same
``mjModel`` and ``mjData``, give the same numbers without that overhead.

Each function is declared to LLVM under a name of ours bound to its address
in the library (``llvm.add_symbol``), not baked in as a ctypes object: numba
then caches the compiled loops on disk, so a new process does not compile
them again. Structs and arrays go as their addresses (``model._address``,
``array.ctypes.data``), 64-bit integers: the same register and width as a
pointer on every 64-bit ABI MuJoCo ships for; on anything else
:data:`AVAILABLE` is False and callers keep their Python paths.

Error handling: the bindings turn ``mju_error`` into a Python exception;
from compiled code it would end the process. The functions here only raise
it on a corrupt model or an exhausted arena, which the Python path would
report as a crash of the episode either way.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
from llvmlite import binding as llvm
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _library() -> ctypes.CDLL | None:
    """Return the MuJoCo shared library next to the bindings (the one they loaded), or None."""
    if ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    here = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(glob.glob(os.path.join(here, pattern))):
            try:
                return ctypes.CDLL(path)
            except OSError:
                continue
    return None


_LIB = _library()
_I64, _I32, _F64 = ir.IntType(64), ir.IntType(32), ir.DoubleType()
_VOID = ir.VoidType()
# Argument kinds: "p" a pointer (passed as a 64-bit integer), "i" an int, "f" a double.
_IR = {"p": _I64, "i": _I32, "f": _F64}
_NB = {"p": types.int64, "i": types.int32, "f": types.float64}


def _bind(name: str, ret: str | None, args: str):
    """Return an intrinsic calling MuJoCo's ``name`` (``ret``: "f" or None for void; ``args``: kinds), or None."""
    try:
        fn = getattr(_LIB, name)
    except AttributeError:
        return None
    symbol = f"twoterm_{name}"
    llvm.add_symbol(symbol, ctypes.cast(fn, ctypes.c_void_p).value)
    ret_ir = _F64 if ret == "f" else _VOID

    def typed(argtys):
        sig = (types.float64 if ret == "f" else types.void)(*argtys)

        def codegen(context, builder, signature, values):
            fnty = ir.FunctionType(ret_ir, [_IR[k] for k in args])
            f = cgutils.get_or_insert_function(builder.module, fnty, symbol)
            vals = [context.cast(builder, v, t, _NB[k]) for v, t, k in zip(values, signature.args, args)]
            out = builder.call(f, vals)
            return out if ret == "f" else context.get_dummy_value()

        return sig, codegen

    # numba's intrinsics take no *args: one fixed arity per signature used here.
    if len(args) == 2:
        def call(typingctx, a, b):
            return typed((a, b))
    elif len(args) == 3:
        def call(typingctx, a, b, c):
            return typed((a, b, c))
    elif len(args) == 4:
        def call(typingctx, a, b, c, d):
            return typed((a, b, c, d))
    elif len(args) == 5:
        def call(typingctx, a, b, c, d, e):
            return typed((a, b, c, d, e))
    elif len(args) == 6:
        def call(typingctx, a, b, c, d, e, f):
            return typed((a, b, c, d, e, f))
    else:
        raise ValueError(f"no intrinsic of arity {len(args)}")
    call.__name__ = name
    return intrinsic(call)


if _LIB is not None:
    #: mjtNum mj_geomDistance(const mjModel*, const mjData*, int geom1, int geom2, mjtNum distmax, mjtNum fromto[6])
    geom_distance = _bind("mj_geomDistance", "f", "ppiifp")
    #: void mj_step1(const mjModel*, mjData*), mj_step2(const mjModel*, mjData*)
    step1 = _bind("mj_step1", None, "pp")
    step2 = _bind("mj_step2", None, "pp")
    #: void mj_jacSite(const mjModel*, const mjData*, mjtNum* jacp, mjtNum* jacr, int site)
    jac_site = _bind("mj_jacSite", None, "ppppi")
    #: void mj_fullM(const mjModel*, mjtNum* dst, const mjtNum* M)
    full_m = _bind("mj_fullM", None, "ppp")
    AVAILABLE = None not in (geom_distance, step1, step2, jac_site, full_m)
else:  # pragma: no cover - no shared library beside the bindings, or not a 64-bit platform
    geom_distance = step1 = step2 = jac_site = full_m = None
    AVAILABLE = False
