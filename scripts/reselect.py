"""Re-run the do-no-harm selection of a finished training run over its checkpoints with more
validation episodes than training used, to see whether the checkpoint training selected stays the
best when the validation is less noisy.

Each checkpoint ``RUN/checkpoints/model_N_steps.zip`` (every ``--every``-th, by decision count) is
validated exactly as in training (:class:`coop_envs.agents.evaluate.Validator`: the run's scenarios,
nominal and its ``eval_mismatch``, seeds 90000 + k, its ``harm_tolerance``), with ``--episodes``
episodes per plant and the fallback of ``--fallback-sigma`` (default: the run's). Prints a Markdown
table (decisions, admissible, score) and the best admissible checkpoint; ``--json`` writes the curve.

Run: ``python scripts/reselect.py RUN [--episodes 8] [--every 2] [--fallback-sigma 8|off] [--json F]``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

from coop_envs.agents.evaluate import Validator, agent_policy, run_config
from coop_envs.agents.train import worker_env_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run directory of coop-envs train (with checkpoints/)")
    parser.add_argument("--episodes", type=int, default=8, help="validation episodes per plant and scenario")
    parser.add_argument("--every", type=int, default=1, help="validate every k-th checkpoint")
    parser.add_argument("--fallback-sigma", default=None, help="the fallback's sigma, or off (default: the run's)")
    parser.add_argument("--json", type=Path, default=None, help="also write the curve here")
    args = parser.parse_args()
    sigma = None if args.fallback_sigma is None else math.inf if args.fallback_sigma == "off" else float(
        args.fallback_sigma)
    checkpoints = sorted((args.run / "checkpoints").glob("model_*_steps.zip"),
                         key=lambda p: int(re.findall(r"\d+", p.stem)[0]))[:: args.every]
    config = run_config(checkpoints[0])
    envs = tuple(dict.fromkeys(worker_env_config(config, k) for k in range(config.n_envs)))
    validator = Validator(envs, config.eval_mismatch, args.episodes, config.harm_tolerance)
    print("| decisions | admissible | score |\n|---|---|---|")
    curve, best = [], None
    for path in checkpoints:
        _, act, _ = agent_policy(path, sigma)
        res = validator.run(act) | {"decisions": int(re.findall(r"\d+", path.stem)[0]), "model": str(path)}
        curve.append(res)
        if res["admissible"] and (best is None or res["score"] > best["score"]):
            best = res
        print(f"| {res['decisions']} | {res['admissible']} | {res['score']:+.4f} |", flush=True)
    if best is not None:
        print(f"\nbest admissible: {best['model']} (score {best['score']:+.4f})")
    else:
        print("\nno checkpoint is admissible")
    if args.json is not None:
        args.json.write_text(json.dumps(curve, indent=2, allow_nan=True))


if __name__ == "__main__":
    main()
