"""coop-envs: Gymnasium environments for cooperative manipulation with impedance control.

Importing the package registers ``CoopImpedance-v1`` and ``CoopImpedanceResidual-v2`` (the
residual-RL env of ``coop_envs.agents.residual_env``; it needs no torch or stable-baselines3), and their
previous versions (docs/versioning.md: ``CoopImpedance-v0``; ``CoopImpedanceResidual-v1``, whose reward
is the improvement over a counterfactual base episode, v2's the plain tracking terms; ``-v0``: v1 resets
into the welds' rest state, observes the ideal arms at one instant, and the residual env's base is the
robust cascade), with Gymnasium's ``register``,
the mechanism Gymnasium documents. Gymnasium 1.x has no plugin entry
points, so a process that never imports the package (a ``SubprocVecEnv`` worker started with spawn or
forkserver, a Ray worker) finds the ids through their module-qualified form,
``gym.make("coop_envs:CoopImpedanceResidual-v0")``, which imports the package first.
``gym.make_vec(ID, num_envs=N)`` builds the native vector env of :mod:`coop_envs.agents.vector_env` (the
spec's ``vector_entry_point``; the residual env's steps all N decisions in one compiled call).
The import also chooses a headless OpenGL backend when there is no display (:mod:`coop_envs.gl`) and a
writable Numba cache (:mod:`coop_envs.jit`); it imports neither MuJoCo nor Numba.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from coop_envs import gl, jit

__version__ = "0.1.0"

_ENV = ("coop_envs.env:CoopImpedanceEnv", "coop_envs.agents.vector_env:make_vector_env")
_RESIDUAL = ("coop_envs.agents.residual_env:CoopImpedanceResidualEnv",
             "coop_envs.agents.vector_env:make_residual_vector_env")
# id -> ((entry point, vector entry point), the version's constructor defaults); CoopImpedance-v1 and
# CoopImpedanceResidual-v1 take the class defaults, so that configs (which name no id) keep their meaning.
# The vector entry point is what gym.make_vec uses by default (docs/envs/).
ENV_IDS: dict[str, tuple[tuple[str, str], dict[str, object]]] = {
    "CoopImpedance-v1": (_ENV, {}),
    "CoopImpedance-v0": (_ENV, {"rest_reset": False, "same_instant_ee": False}),
    "CoopImpedanceResidual-v2": (_RESIDUAL, {"default_reward_baseline": "none"}),
    "CoopImpedanceResidual-v1": (_RESIDUAL, {}),
    "CoopImpedanceResidual-v0": (_RESIDUAL, {"variant": "thesis", "rest_reset": False}),
}


def register_envs() -> None:
    """Register the suite's env ids with Gymnasium (idempotent)."""
    for env_id, ((entry_point, vector_entry_point), kwargs) in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point, kwargs=kwargs)


gl.choose_backend()
jit.configure_cache()
register_envs()
