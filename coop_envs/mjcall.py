"""Calling MuJoCo's ``mj_step`` (and a few other engine functions) from Numba-compiled code.

The ``mujoco`` Python package ships its shared library (``libmujoco.so.X.Y.Z`` on Linux,
``libmujoco.X.Y.Z.dylib`` on macOS, ``mujoco.dll`` on Windows) next to its extension modules; the
bindings load that file, so opening the same file with :mod:`ctypes` gives the same library
instance (one copy of MuJoCo's global state). The raw ``mjModel*`` / ``mjData*`` pointers are the
bindings' ``MjModel._address`` / ``MjData._address``. :func:`call_mj_step` is a Numba intrinsic
that calls ``mj_step`` (or any ``void f(const mjModel*, mjData*)``: ``mj_forward``,
``mj_fwdPosition``, ...) through its address, so compiled functions using it stay cacheable (no
ctypes object is baked into them); :func:`call_mj_forward_skip`, :func:`call_mj_jac_site` and
:func:`call_mj_integrate_pos` do the same for those three signatures (array arguments as addresses,
``arr.ctypes.data``).

:func:`mj_step_address` returns None, with one :class:`MjStepUnavailable` warning per process,
when the library cannot be found or its version differs from the bindings'; callers then fall back
to a Python loop of ``mujoco.mj_step``. :func:`mj_function_address` gives any other function's
address from the same library (None where mj_step_address is None).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import pickle
import sys
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import mujoco
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


class MjStepUnavailable(RuntimeWarning):
    """mj_step cannot be called from compiled code here; the Python loop is used instead."""


def _library_candidates() -> list[Path]:
    """Files in the mujoco package directory that can be MuJoCo's shared library, best first."""
    pkg = Path(mujoco.__file__).parent
    if sys.platform == "win32":
        patterns = ["mujoco.dll", "mujoco*.dll"]
    elif sys.platform == "darwin":
        patterns = ["libmujoco*.dylib", "../mujoco.framework/Versions/A/mujoco"]
    else:
        patterns = [f"libmujoco.so.{mujoco.__version__}", "libmujoco.so*"]
    found: list[Path] = []
    for pattern in patterns:
        for path in sorted(pkg.glob(pattern)):
            if path.is_file() and path not in found:
                found.append(path)
    return found


@functools.cache
def _library() -> ctypes.CDLL | str:
    """The MuJoCo library the bindings use, or the reason it cannot be opened."""
    reason = "no MuJoCo shared library in the mujoco package directory"
    for path in _library_candidates():
        try:
            lib = ctypes.CDLL(str(path))
            lib.mj_versionString.restype = ctypes.c_char_p
            version = lib.mj_versionString().decode()
        except (OSError, AttributeError) as exc:
            reason = f"{path}: {exc}"
            continue
        if version != mujoco.mj_versionString():
            reason = f"{path} is MuJoCo {version}, the bindings are {mujoco.mj_versionString()}"
            continue
        return lib
    return reason


@functools.cache
def mj_step_address() -> int | None:
    """Address of ``mj_step`` in the library the bindings use, or None (with one warning)."""
    lib = _library()
    if isinstance(lib, str):
        warnings.warn(
            f"coop_envs: cannot call mj_step from compiled code ({lib}); using the slower Python loop",
            MjStepUnavailable,
            stacklevel=2,
        )
        return None
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value


def mj_function_address(name: str) -> int | None:
    """Address of the MuJoCo function ``name`` (e.g. ``"mj_fwdPosition"``) in the library the bindings
    use; None where :func:`mj_step_address` is None. Raises AttributeError for a name it lacks."""
    if mj_step_address() is None:
        return None
    lib = _library()
    assert not isinstance(lib, str)
    return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value


_I8P = ir.IntType(8).as_pointer()
_I32 = ir.IntType(32)
_F64P = ir.DoubleType().as_pointer()


def _call(builder: Any, fn_address: Any, arg_types: list[Any], args: list[Any]) -> None:
    """Emit a call of the void C function at ``fn_address`` (an integer) with LLVM ``args``."""
    fnty = ir.FunctionType(ir.VoidType(), arg_types)
    builder.call(builder.inttoptr(fn_address, fnty.as_pointer()), args)


@intrinsic
def call_mj_step(typingctx, fn_address, model_address, data_address):  # type: ignore[no-untyped-def]
    """``mj_step(m, d)`` through the function's address (all three arguments are integers); any other
    ``void f(const mjModel*, mjData*)`` (mj_forward, mj_fwdPosition, mj_fwdVelocity) alike."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        _call(builder, args[0], [_I8P, _I8P], [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call_mj_forward_skip(typingctx, fn_address, model_address, data_address, skipstage, skipsensor):  # type: ignore[no-untyped-def]
    """``mj_forwardSkip(m, d, skipstage, skipsensor)`` through the function's address (integers)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        _call(builder, args[0], [_I8P, _I8P, _I32, _I32],
              [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P), builder.trunc(args[3], _I32),
               builder.trunc(args[4], _I32)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call_mj_jac_site(typingctx, fn_address, model_address, data_address, jacp, jacr, site):  # type: ignore[no-untyped-def]
    """``mj_jacSite(m, d, jacp, jacr, site)`` through the function's address; ``jacp`` / ``jacr``: the
    addresses of two (3, nv) float64 C arrays (integers, like the rest)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        _call(builder, args[0], [_I8P, _I8P, _F64P, _F64P, _I32],
              [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P), builder.inttoptr(args[3], _F64P),
               builder.inttoptr(args[4], _F64P), builder.trunc(args[5], _I32)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call_mj_integrate_pos(typingctx, fn_address, model_address, qpos, qvel, dt):  # type: ignore[no-untyped-def]
    """``mj_integratePos(m, qpos, qvel, dt)`` through the function's address; ``qpos`` / ``qvel``: the
    addresses of float64 arrays of nq / nv entries; ``dt`` a float."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        _call(builder, args[0], [_I8P, _F64P, _F64P, ir.DoubleType()],
              [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _F64P), builder.inttoptr(args[3], _F64P),
               args[4]])
        return context.get_dummy_value()

    return sig, codegen


def cache_depends_on(dispatcher: Any, *modules: ModuleType) -> None:
    """Make a ``cache=True`` Numba dispatcher's on-disk cache stale when any of ``modules`` changes.

    Numba checks only the source file of the cached function itself; a function that inlines compiled
    code from other files (here: the env core and the controller kernel into the fused loop) would
    otherwise keep running stale machine code after those files change. The cache's source stamp
    becomes a hash of its own stamp and the other files' contents. Best effort: Numba internals.
    """
    try:
        cache_file = dispatcher._cache._cache_file
        digest = hashlib.sha256(pickle.dumps(cache_file._source_stamp))
        for module in modules:
            digest.update(Path(module.__file__ or "").read_bytes())
        cache_file._source_stamp = digest.hexdigest()
    except (AttributeError, OSError):
        return
