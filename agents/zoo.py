"""rl-zoo3 hyper-parameters for both env ids: ``python -m rl_zoo3.train --algo ppo --env ENV_ID
--gym-packages coop_envs --conf-file coop_envs.agents.zoo`` (rl-zoo3 reads this module's
:data:`hyperparams`, keyed by env id, as it reads its own ``hyperparams/ppo.yml``).

They are the shipped agent's PPO settings, read from its training config (:data:`SOURCE`,
``configs/train/residual_mfid_ppo_fallback.yaml``), so the two never differ: workers, rollout length,
batch, epochs, learning rate, discount, network, initial log standard deviation, VecNormalize of
observations and rewards (clipped at 10, the run's discount), and for ``CoopImpedanceResidual-v1`` the
run's env config. What ``coop-envs train`` adds and the zoo does not do: the zero-initialised action
layer (the residual starts at exactly zero), the second training scenario (worker k runs
``scenarios[k % 2]``; the zoo's workers all run the first), the do-no-harm model selection, the
fallback envelope and the wall-time limit. ``CoopImpedance-v1`` (whole joint torques at 1 kHz) takes
the same PPO settings, a starting point, not a tuned result.
"""

from __future__ import annotations

from typing import Any

from coop_envs.agents.train import TrainConfig, load_train_config

from coop_envs.config import to_dict

SOURCE = "residual_mfid_ppo_fallback"


def ppo_hyperparams(config: TrainConfig) -> dict[str, Any]:
    """rl-zoo3's PPO entry (``hyperparams/ppo.yml`` keys) of a PPO training config, without env_kwargs."""
    arch = list(config.net_arch)
    return {
        "n_envs": config.n_envs,
        "n_timesteps": config.total_timesteps,
        "policy": "MlpPolicy",
        "n_steps": config.n_steps,
        "batch_size": config.batch_size,
        "n_epochs": config.n_epochs,
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0} if config.normalize else False,
        "policy_kwargs": {"net_arch": {"pi": arch, "vf": list(arch)}, "log_std_init": config.log_std_init},
    }


def zoo_hyperparams(name: str = SOURCE) -> dict[str, dict[str, Any]]:
    """rl-zoo3 hyper-parameters for both env ids from the training config ``name``."""
    config = load_train_config(name)
    env = to_dict(config.env)
    if config.scenarios:
        env["scenario"] = config.scenarios[0]
    return {
        "CoopImpedanceResidual-v1": {**ppo_hyperparams(config), "env_kwargs": {"config": env}},
        "CoopImpedance-v1": ppo_hyperparams(config),
    }


hyperparams = zoo_hyperparams()
