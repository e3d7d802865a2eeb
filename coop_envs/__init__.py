"""coop-envs: Gymnasium environments for cooperative manipulation with impedance control.

Importing the package registers ``CoopImpedance-v0`` and ``CoopImpedanceResidual-v0`` (the
residual-RL env of ``coop_envs.agents.residual_env``; it needs no torch or stable-baselines3) with
Gymnasium: at once if Gymnasium is already imported, else right after Gymnasium's own import (a
post-import hook), so ``import coop_envs`` stays light and ``coop-envs --help`` fast. It also chooses
a headless OpenGL backend when there is no display (:mod:`coop_envs.gl`) and a writable Numba cache
(:mod:`coop_envs.jit`); it imports neither MuJoCo, NumPy nor Numba.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
from collections.abc import Sequence

from coop_envs import gl, jit

__version__ = "0.1.0"

ENV_IDS = {
    "CoopImpedance-v0": "coop_envs.env:CoopImpedanceEnv",
    "CoopImpedanceResidual-v0": "coop_envs.agents.residual_env:CoopImpedanceResidualEnv",
}


def register_envs() -> None:
    """Register the suite's env ids with Gymnasium (idempotent)."""
    from gymnasium.envs.registration import register, registry

    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds ``gymnasium`` through the other finders and registers the envs once its module has run."""

    def find_spec(
        self, name: str, path: Sequence[str] | None = None, target: types.ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        loader = spec.loader if spec is not None else None
        if loader is not None and hasattr(loader, "exec_module"):
            exec_module = loader.exec_module

            def exec_and_register(module: types.ModuleType) -> None:
                exec_module(module)
                register_envs()

            loader.exec_module = exec_and_register  # type: ignore[method-assign]
        return spec


gl.choose_backend()
jit.configure_cache()
if "gymnasium" in sys.modules:
    register_envs()
else:
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
