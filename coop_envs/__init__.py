"""coop-envs: Gymnasium environments for cooperative manipulation with impedance control.

Importing the package registers ``CoopImpedance-v0`` and ``CoopImpedanceResidual-v0`` (the
residual-RL env of ``coop_envs.agents.residual_env``; it needs no torch or stable-baselines3) with
Gymnasium's ``register``, the mechanism Gymnasium documents. Gymnasium 1.x has no plugin entry
points, so a process that never imports the package (a ``SubprocVecEnv`` worker started with spawn or
forkserver, a Ray worker) finds the ids through their module-qualified form,
``gym.make("coop_envs:CoopImpedanceResidual-v0")``, which imports the package first.
The import also chooses a headless OpenGL backend when there is no display (:mod:`coop_envs.gl`) and a
writable Numba cache (:mod:`coop_envs.jit`); it imports neither MuJoCo nor Numba.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from coop_envs import gl, jit

__version__ = "0.1.0"

ENV_IDS = {
    "CoopImpedance-v0": "coop_envs.env:CoopImpedanceEnv",
    "CoopImpedanceResidual-v0": "coop_envs.agents.residual_env:CoopImpedanceResidualEnv",
}


def register_envs() -> None:
    """Register the suite's env ids with Gymnasium (idempotent)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)


gl.choose_backend()
jit.configure_cache()
register_envs()
