"""Training throughput of the residual env under SB3's SubprocVecEnv: decisions/s and gradient steps/s.

Usage: ``python scripts/train_throughput.py [--algorithms PPO SAC] [--workers 1 2] [--decisions N]
[--reference]``. For each algorithm and worker count, on the env of the committed agent's config
(configs/train/residual_fid_ppo.yaml: set-point wall channels over cascade_pi_fid, counterfactual
reward): PPO with that config's hyper-parameters, SAC with configs/train/residual_sac.yaml's; ``n_envs``
workers in a SubprocVecEnv (also for one worker); SAC's ``learning_starts`` at 256 decisions and no
critic warm-up (so that gradient steps are taken in a short run); no VecNormalize, validation or
checkpoints; wall time of ``model.learn`` for ``--decisions`` decisions per worker. ``--reference`` runs
the envs with ``fast=False`` (the plain Python path). Prints one JSON line per run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from coop_envs.agents.residual_env import CoopImpedanceResidualEnv
from coop_envs.agents.train import _gradient_steps, build_model, load_train_config

from coop_envs.config import CONFIG_ROOT


def measure(algorithm: str, workers: int, decisions: int, reference: bool) -> dict[str, float | int | str]:
    """One timed training run; returns decisions/s and gradient steps/s (wall clock)."""
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    ppo = load_train_config(CONFIG_ROOT / "train" / "residual_fid_ppo.yaml")
    cfg = ppo if algorithm == "PPO" else load_train_config(CONFIG_ROOT / "train" / "residual_sac.yaml")
    cfg = dataclasses.replace(cfg, env=ppo.env, n_envs=workers, total_timesteps=decisions * workers,
                              progress_bar=False, learning_starts=256, critic_warmup=0)
    torch.set_num_threads(cfg.torch_threads)
    kwargs: dict[str, object] = {"config": cfg.env, "fast": not reference}
    env = make_vec_env(CoopImpedanceResidualEnv, n_envs=workers, seed=cfg.seed, vec_env_cls=SubprocVecEnv,
                       env_kwargs=kwargs)
    model = build_model(cfg, env, None)
    t0 = time.perf_counter()
    model.learn(total_timesteps=cfg.total_timesteps)
    wall = time.perf_counter() - t0
    updates = _gradient_steps(model, cfg)
    env.close()
    return {"algorithm": algorithm, "workers": workers, "path": "reference" if reference else "fast",
            "decisions": int(model.num_timesteps), "gradient_steps": int(updates), "wall_s": wall,
            "decisions_per_s": model.num_timesteps / wall, "gradient_steps_per_s": updates / wall}


def main() -> None:
    """Parse the arguments and print one JSON line per (algorithm, workers)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithms", nargs="+", default=["PPO", "SAC"])
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--decisions", type=int, default=1024, help="decisions per worker")
    parser.add_argument("--reference", action="store_true", help="fast=False envs")
    args = parser.parse_args()
    for algorithm in args.algorithms:
        for workers in args.workers:
            print(json.dumps(measure(algorithm, workers, args.decisions, args.reference)), flush=True)


if __name__ == "__main__":
    main()
