"""Print the cascade's metrics per robot pair (Philips, Panda, UR5) side by side, as a Markdown table.

Each cell is one episode (seed 0) of ``coop-envs evaluate --scenario S --arm-model A`` (the scenario's
own controller config on that pair, nominal models); the peak torque is also given as the largest
|tau_j| / limit_j over the episode. Run: ``coop-envs experiment robots-table [--scenarios S ...]``.
"""

from __future__ import annotations

import argparse

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import metrics, rollout

from coop_envs.env import CoopImpedanceEnv

ARMS = ("philips", "panda", "ur5")
KEYS = (
    "position_error_rms",
    "rotation_error_rms",
    "internal_force_rms",
    "internal_moment_rms",
    "internal_force_peak_settled",
    "contact_force_overshoot_pct",
    "contact_force_steady_state_error",
    "peak_torque",
    "grasp_drift_max_position",
    "clipped_actions",
    "terminated",
)


def main(argv: list[str] | None = None) -> None:
    """Run and print."""
    parser = argparse.ArgumentParser(prog="coop-envs experiment robots-table", description=__doc__)
    parser.add_argument("--scenarios", nargs="+", default=["free_motion_internal", "wall_all_loops"])
    args = parser.parse_args(argv)
    for scenario in args.scenarios:
        cols: dict[str, dict[str, float]] = {}
        for arm in ARMS:
            env = CoopImpedanceEnv(scenario=scenario, arm_model=arm)
            policy = CascadePolicy(load_controller_config(env.scenario.controller).for_scene(env.scene), 2)
            run = rollout(env, policy, 0)
            contact = env.scenario.contact.ramp.start if env.scenario.contact is not None else None
            cols[arm] = {k: float(v) for k, v in metrics(run, contact).items()}
            cols[arm]["peak_torque / limit"] = float((np.abs(run.arrays()["torque"]) / env.action_scale).max())
            env.close()
        print(f"\n{scenario}\n\n| metric | " + " | ".join(ARMS) + " |\n|---|" + "---|" * len(ARMS))
        for k in (*KEYS, "peak_torque / limit"):
            print(f"| {k} | " + " | ".join(f"{cols[a].get(k, float('nan')):.4g}" for a in ARMS) + " |")


if __name__ == "__main__":
    main()
