"""Training throughput of the recommended agent's setting (residual_mfid_ppo_fallback's env design):
decisions/s and gradient steps/s, PPO and SAC, one worker (DummyVecEnv) and two (SubprocVecEnv).

Usage: ``coop-envs experiment train-throughput --out DIR [--seconds 120]``. Each variant is
configs/train/residual_mfid_ppo_fallback.yaml (set-point wall channels over cascade_pi_mfid, counterfactual
reward, two scenarios) with ``time_limit_s`` = ``--seconds`` and no do-no-harm validation or checkpoints during
the run (``eval_every``, ``checkpoint_every`` 1e8): ``ppo_1`` (n_envs 1, dummy), ``ppo_2`` (n_envs 2,
subproc), ``sac_1`` and ``sac_2`` (SAC with learning rate 3e-4, batch 256, buffer 2e5, 2,000 decisions
before learning, one gradient step per decision: ``gradient_steps`` = n_envs; no VecNormalize). The
variants run one after another, each as ``coop-envs train --config DIR/NAME.yaml --out DIR/NAME`` in
its own process; the table is read from the runs' ``run.json`` (wall time of the whole run). Run it with
a warm Numba cache (after any ``coop-envs`` command): a first compilation falls inside the first run's
wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import yaml
from coop_envs.agents.train import TrainConfig, load_train_config

from coop_envs.config import to_dict


def variants(seconds: float) -> dict[str, TrainConfig]:
    """The four timed configs (see the module docstring)."""
    base = load_train_config("residual_mfid_ppo_fallback")
    common = {"time_limit_s": seconds, "eval_every": 100_000_000, "checkpoint_every": 100_000_000}
    ppo_only = {f: TrainConfig.__dataclass_fields__[f].default for f in ("n_steps", "n_epochs")}  # back to defaults
    sac = {"algorithm": "SAC", "normalize": False, "fallback_sigma": None, "learning_rate": 3e-4, "batch_size": 256,
           "buffer_size": 200_000,
           "learning_starts": 2_000, **ppo_only}
    return {
        "ppo_1": dataclasses.replace(base, name="ppo_1", n_envs=1, vec_env="dummy", **common),
        "ppo_2": dataclasses.replace(base, name="ppo_2", n_envs=2, vec_env="subproc", **common),
        "sac_1": dataclasses.replace(base, name="sac_1", n_envs=1, vec_env="dummy", gradient_steps=1, **sac, **common),
        "sac_2": dataclasses.replace(base, name="sac_2", n_envs=2, vec_env="subproc", gradient_steps=2, **sac,
                                     **common),
    }


def main(argv: list[str] | None = None) -> None:
    """Run the variants and print the table (markdown)."""
    parser = argparse.ArgumentParser(prog="coop-envs experiment train-throughput",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for the configs and runs")
    parser.add_argument("--seconds", type=float, default=120.0, help="wall time of each run [s]")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    print("| algorithm | workers | vec env | decisions | decisions/s | gradient steps/s |")
    print("|---|---|---|---|---|---|")
    for name, cfg in variants(args.seconds).items():
        path = args.out / f"{name}.yaml"
        path.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
        subprocess.run([sys.executable, "-m", "coop_envs.cli", "train", "--config", str(path), "--out",
                        str(args.out / name), "--overwrite"], check=True, capture_output=True)
        run = json.loads((args.out / name / "run.json").read_text())
        print(f"| {cfg.algorithm} | {cfg.n_envs} | {cfg.vec_env} | {run['env_decisions']} | "
              f"{run['env_decisions_per_s']:.1f} | {run['gradient_steps_per_s']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
