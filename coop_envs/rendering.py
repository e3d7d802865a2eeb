"""Rendering of CoopImpedance-v0: the image-size check, the offscreen renderer (a missing GL backend
is a RenderingError saying what to install), the human viewer. Functions of the env, which calls them;
the backend itself is chosen by :mod:`coop_envs.gl` before MuJoCo is imported."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

from coop_envs import gl
from coop_envs.errors import ConfigError, RenderingError

if TYPE_CHECKING:
    from coop_envs.env import CoopImpedanceEnv

Array = NDArray[np.float64]


def check_image_size(env: CoopImpedanceEnv) -> None:
    """Reject a width / height outside 1 .. the scene's offscreen buffer (MJCF visual/global offwidth)."""
    buffer = env.physics.model.vis.global_
    for name, value, limit in (("width", env.width, buffer.offwidth), ("height", env.height, buffer.offheight)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 1 <= value <= limit:
            raise ConfigError(
                f"{name}: expected an integer from 1 to {limit} px (the scene's offscreen buffer), got {value!r}"
            )


def offscreen_renderer(env: CoopImpedanceEnv) -> mujoco.Renderer:
    """The offscreen renderer, created on first use; a missing GL backend is a RenderingError saying
    what to install."""
    if env._renderer is None:
        try:
            env._renderer = mujoco.Renderer(env.physics.model, env.height, env.width)
        except Exception as exc:  # mujoco.FatalError, or the backend's ImportError / RuntimeError
            raise RenderingError(
                f"offscreen rendering failed with MUJOCO_GL={gl.backend()}: {exc}. {gl.INSTALL_HINT}"
            ) from exc
    return env._renderer


def render(env: CoopImpedanceEnv) -> NDArray[np.uint8] | None:
    """An RGB image (height, width, 3) from the overview camera, or update the human viewer.

    ``human`` without a display renders offscreen (nothing is shown; a warning was given at
    construction), so the process never dies in GLFW on a headless machine.
    """
    if env.render_mode == "human" and gl.has_display():
        if env._viewer is None:
            from mujoco import viewer  # a plain `import mujoco.viewer` here would shadow the module

            env._viewer = viewer.launch_passive(env.physics.model, env.physics.data)
        env._viewer.sync()
        return None
    if env.render_mode is None:
        return None
    renderer = offscreen_renderer(env)
    renderer.update_scene(env.physics.data, camera="overview")
    image = renderer.render()
    return image if env.render_mode == "rgb_array" else None


def close(env: CoopImpedanceEnv) -> None:
    """Release the renderer and viewer."""
    if env._renderer is not None:
        env._renderer.close()
        env._renderer = None
    if env._viewer is not None:
        env._viewer.close()
        env._viewer = None
