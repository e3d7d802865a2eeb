"""Headless-safe choice of MuJoCo's OpenGL backend.

MuJoCo picks its backend from ``MUJOCO_GL`` when it is imported; unset, it uses GLFW, which needs a
display (``rgb_array`` rendering then raises ``mujoco.FatalError`` and the ``human`` viewer kills
the process). :func:`choose_backend` (run by ``import coop_envs``, before MuJoCo is imported) sets
``MUJOCO_GL`` when it is unset and there is no display: ``egl`` if libEGL offers a device
(``eglQueryDevicesEXT``: a GPU, or Mesa's software device), else ``osmesa`` if libOSMesa loads. An
explicit ``MUJOCO_GL`` is always respected.
"""

from __future__ import annotations

import ctypes
import os
import sys

INSTALL_HINT = (
    "offscreen rendering needs EGL (apt-get install libegl1; a GPU driver or Mesa provides the device) "
    "or OSMesa (apt-get install libosmesa6), or MUJOCO_GL set to a working backend (egl, osmesa, glfw)"
)


def has_display() -> bool:
    """True if an X11 or Wayland display is configured (a window, hence ``human`` mode, may open)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def egl_device_available() -> bool:
    """True if libEGL loads and reports at least one device (what MuJoCo's EGL context uses)."""
    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return False
    get_proc = egl.eglGetProcAddress
    get_proc.restype = ctypes.c_void_p
    get_proc.argtypes = [ctypes.c_char_p]
    address = get_proc(b"eglQueryDevicesEXT")
    if not address:
        return False
    query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_int))(address)
    count = ctypes.c_int(0)
    return bool(query(0, None, ctypes.byref(count))) and count.value > 0


def osmesa_available() -> bool:
    """True if libOSMesa loads."""
    for name in ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"):
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def _align_pyopengl_platform() -> None:
    """MuJoCo's EGL / OSMesa backends require ``PYOPENGL_PLATFORM`` to match ``MUJOCO_GL``. A process
    that imported MuJoCo exports the one it used to its children; a child that sets another
    ``MUJOCO_GL`` would then fail to render. Here ``MUJOCO_GL``, the explicit choice, wins."""
    chosen = os.environ.get("MUJOCO_GL", "").lower()
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    if chosen in ("egl", "osmesa") and platform and platform != chosen and "OpenGL" not in sys.modules:
        os.environ["PYOPENGL_PLATFORM"] = chosen


def choose_backend() -> str | None:
    """Set ``MUJOCO_GL`` (``egl``, else ``osmesa``) on a Linux machine without a display, unless it is
    set or MuJoCo is already imported (then it is too late); returns the backend set, or None."""
    _align_pyopengl_platform()
    if "MUJOCO_GL" in os.environ or has_display() or not sys.platform.startswith("linux") or "mujoco" in sys.modules:
        return None
    for name, available in (("egl", egl_device_available), ("osmesa", osmesa_available)):
        if available():
            os.environ["MUJOCO_GL"] = name
            return name
    return None


def backend() -> str:
    """The backend MuJoCo uses (``MUJOCO_GL``, ``glfw`` when unset)."""
    return os.environ.get("MUJOCO_GL", "") or "glfw"
