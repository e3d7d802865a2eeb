"""coop-envs: Gymnasium environments for cooperative manipulation with impedance control.

Importing the package registers ``CoopImpedance-v0`` and ``CoopImpedanceResidual-v0`` (the
residual-RL env of ``coop_envs.agents.residual_env``; it needs no torch or stable-baselines3).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

if "CoopImpedance-v0" not in registry:
    register(id="CoopImpedance-v0", entry_point="coop_envs.env:CoopImpedanceEnv")
if "CoopImpedanceResidual-v0" not in registry:
    register(id="CoopImpedanceResidual-v0", entry_point="coop_envs.agents.residual_env:CoopImpedanceResidualEnv")
