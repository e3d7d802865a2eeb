"""Calling MuJoCo's ``mj_step`` from Numba-compiled code.

The ``mujoco`` Python package ships its shared library (``libmujoco.so.X.Y.Z`` on Linux,
``libmujoco.X.Y.Z.dylib`` on macOS, ``mujoco.dll`` on Windows) next to its extension modules; the
bindings load that file, so opening the same file with :mod:`ctypes` gives the same library
instance (one copy of MuJoCo's global state). The raw ``mjModel*`` / ``mjData*`` pointers are the
bindings' ``MjModel._address`` / ``MjData._address``. :func:`call_mj_step` is a Numba intrinsic
that calls ``mj_step`` through its address, so compiled functions using it stay cacheable (no
ctypes object is baked into them).

:func:`mj_step_address` returns None, with one :class:`MjStepUnavailable` warning per process,
when the library cannot be found or its version differs from the bindings'; callers then fall back
to a Python loop of ``mujoco.mj_step``.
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
def mj_step_address() -> int | None:
    """Address of ``mj_step`` in the library the bindings use, or None (with one warning)."""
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
        return ctypes.cast(lib.mj_step, ctypes.c_void_p).value
    warnings.warn(
        f"coop_envs: cannot call mj_step from compiled code ({reason}); using the slower Python loop",
        MjStepUnavailable,
        stacklevel=2,
    )
    return None


@intrinsic
def call_mj_step(typingctx, fn_address, model_address, data_address):  # type: ignore[no-untyped-def]
    """``mj_step(m, d)`` through the function's address (all three arguments are integers)."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], i8p), builder.inttoptr(args[2], i8p)])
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
