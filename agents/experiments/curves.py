"""Summarise the do-no-harm training curves (``eval.json``) of training runs, one row per run.

Per run: decisions trained, the last admissible evaluation (the selected model is the best
admissible one), the best admissible validation score, and the nominal ``wall_all_loops`` and
``free_motion_internal`` RMS errors of the last evaluation against the base's (the first row).

Run: ``coop-envs experiment curves RUN_DIR [RUN_DIR ...]`` (a ``coop-envs train --out`` directory,
or a sweep's ``tune/trial_ID/run``); ``--label DIR=NAME`` names a row.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _cell(row: dict[str, Any], scenario: str, metric: str) -> float:
    for r in row["rows"]:
        if r["scenario"] == scenario and r["mismatch"] == "nominal":
            return float(r["policy"][metric])
    return float("nan")


def summary(run: Path) -> dict[str, Any]:
    """The row of one run directory (see the module docstring)."""
    curve = json.loads((run / "eval.json").read_text())
    admissible = [r for r in curve if r["admissible"]]
    best = max(admissible, key=lambda r: r["score"])
    first, last = curve[0], curve[-1]
    return {
        "decisions": last["decisions"],
        "last_admissible": admissible[-1]["decisions"],
        "selected": best["decisions"],
        "best_score": best["score"],
        "wall": [_cell(r, "wall_all_loops", m) for r in (first, last)
                 for m in ("contact_force_error_rms", "internal_wrench_error_rms")],
        "free_iw": [_cell(r, "free_motion_internal", "internal_wrench_error_rms") for r in (first, last)],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="coop-envs experiment curves", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories, optionally DIR=LABEL")
    args = parser.parse_args(argv)
    print("| run | decisions | selected at | best admissible score | last admissible at | "
          "nominal wall CF / IW, base -> last | nominal free-motion IW, base -> last |")
    print("|---|---|---|---|---|---|---|")
    for item in args.runs:
        path, _, label = item.partition("=")
        s = summary(Path(path))
        w = s["wall"]
        print(f"| {label or path} | {s['decisions']} | {s['selected']} | {s['best_score']:+.4f} | "
              f"{s['last_admissible']} | {w[0]:.3f} / {w[1]:.4f} -> {w[2]:.3f} / {w[3]:.4f} | "
              f"{s['free_iw'][0]:.4f} -> {s['free_iw'][1]:.4f} |")


if __name__ == "__main__":
    main()
