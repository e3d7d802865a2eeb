"""How much of the oracle's gain an agent captures, per mismatch type, on the same held-out draws.

Run: ``coop-envs experiment oracle-capture ORACLE_JSON EVALUATION_JSON``: ``oracle.json`` of
``coop-envs oracle --seed S --episodes N`` and ``evaluation.json`` of ``coop-envs evaluate --policy
residual --seed S --episodes N`` (same mismatch configs). Draw k of the oracle is evaluate's episode
k; this is checked, not assumed: the seeds must agree and the oracle's base metrics (its zero
residual) must equal evaluate's episodes of the same base controller (``cascade_pi_mfid`` for the
shipped agent) exactly, or the experiment stops with an error.

Per row of the oracle's table (all draws, then per mismatch group active in the draws, then the
nominal draws) and per whole-episode error (contact force CF, internal wrench IW): the gain of the
oracle and of the agent over the base with the oracle table's definition (1 - sum(error) / sum(base
error); in parentheses the IQM over draws of the per-draw gain 1 - error / base error), and the
captured fraction agent gain / oracle gain (in parentheses: agent IQM gain / oracle IQM gain; n/a
when the oracle's is not positive). Early ends: base / oracle / agent. The draws are held-out ones:
the fractions are a measurement, never a target.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from coop_envs.agents.evaluate import PRIMARY_METRICS
from coop_envs.agents.oracle import draw_subsets, gain, iqm_gain

from coop_envs.errors import ConfigError

SHORT = dict(zip(PRIMARY_METRICS, ("CF", "IW"), strict=True))


def paired_draws(oracle: dict[str, Any], evaluation: dict[str, Any]) -> list[dict[str, Any]]:
    """The oracle's draws of one mismatch config, each with ``agent``: evaluate's agent episode on the
    same draw. Raises :class:`ConfigError` unless evaluate ran the oracle's base on the same seeds with
    the same metrics (its first ``len(draws)`` episodes)."""
    draws, name = oracle["draws"], oracle["name"]
    seeds, per = evaluation["seeds"], evaluation["per_episode"]
    if oracle["base"] not in per:
        raise ConfigError(f"{name}: expected evaluate's episodes of the oracle's base {oracle['base']!r}, "
                          f"got {sorted(per)}")
    if [d["seed"] for d in draws] != seeds[: len(draws)]:
        raise ConfigError(f"{name}: expected evaluate's seeds to start with the oracle's "
                          f"{[d['seed'] for d in draws]}, got {seeds}")
    out = []
    for k, d in enumerate(draws):
        base = per[oracle["base"]][k]
        if any(base[m] != d["base"][m] for m in (*PRIMARY_METRICS, "terminated")):
            raise ConfigError(f"{name}, seed {d['seed']}: expected evaluate's {oracle['base']} metrics "
                              f"{ {m: base[m] for m in PRIMARY_METRICS} } to equal the oracle's base "
                              f"{ {m: d['base'][m] for m in PRIMARY_METRICS} } (not the same draw or code)")
        out.append(d | {"agent": per["agent"][k]})
    return out


def capture_rows(oracle: dict[str, Any], evaluation: dict[str, Any]) -> list[dict[str, Any]]:
    """Per row of the oracle's table: draws, and per whole-episode metric the oracle's and the agent's
    gain and IQM gain and the captured fractions (agent / oracle; NaN when the oracle's is <= 0);
    the early ends of base, oracle and agent."""
    draws = paired_draws(oracle, evaluation)
    randomized = len(oracle["table"]) > 1  # the oracle wrote group rows: a randomized config
    rows = []
    for label, ds in draw_subsets(oracle["name"], draws, randomized):
        row: dict[str, Any] = {"type": label, "draws": len(ds)}
        for m in PRIMARY_METRICS:
            base = [d["base"][m] for d in ds]
            for stat, f in (("gain", gain), ("iqm_gain", iqm_gain)):
                o, a = f([d["oracle"][m] for d in ds], base), f([d["agent"][m] for d in ds], base)
                row[f"oracle_{stat}_{m}"], row[f"agent_{stat}_{m}"] = o, a
                row[f"captured_{stat}_{m}"] = a / o if o > 0 else float("nan")
        row["ended_early"] = {k: int(sum(d[k]["terminated"] for d in ds)) for k in ("base", "oracle", "agent")}
        rows.append(row)
    return rows


def _pct(x: float) -> str:
    return "n/a" if x != x else f"{100 * x:+.1f}"


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (gains and fractions in %)."""
    head = ["mismatch type", "draws"] + [
        f"{who} {SHORT[m]} %" for m in PRIMARY_METRICS for who in ("oracle", "agent", "captured")
    ] + ["early ends b / o / a"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for r in rows:
        cells = [r["type"].strip(), str(r["draws"])]
        for m in PRIMARY_METRICS:
            cells += [f"{_pct(r[f'{who}_gain_{m}'])} ({_pct(r[f'{who}_iqm_gain_{m}'])})"
                      for who in ("oracle", "agent", "captured")]
        e = r["ended_early"]
        cells.append(f"{e['base']} / {e['oracle']} / {e['agent']}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    """Print the capture table of every mismatch config in both files."""
    p = argparse.ArgumentParser(prog="coop-envs experiment oracle-capture", description=__doc__.split("\n\n")[0])
    p.add_argument("oracle", type=Path, metavar="ORACLE_JSON", help="oracle.json of coop-envs oracle")
    p.add_argument("evaluation", type=Path, metavar="EVALUATION_JSON",
                   help="evaluation.json of coop-envs evaluate --policy residual (same --seed)")
    args = p.parse_args(argv)
    docs = []
    for path in (args.oracle, args.evaluation):
        try:
            docs.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{path}: expected a JSON file, got {exc}") from exc
    oracle, evaluation = docs[0].get("mismatches", {}), docs[1]
    names = [n for n in oracle if n in evaluation]
    if not names:
        raise ConfigError(f"expected a mismatch config in both files, got {sorted(oracle)} and {sorted(evaluation)}")
    for name in names:
        o = oracle[name]
        print(f"\n{name} / {o['scenario']}: agent {evaluation[name]['model']} against the oracle "
              f"({o['residual']} {o['setpoint_channels']}, gating {'on' if o['gating'] else 'off'}, budget "
              f"{o['budget']}), both over the base {o['base']}; gain % = 1 - sum(error) / sum(base error), in () "
              "the IQM over draws of the per-draw gain; captured = agent gain / oracle gain\n")
        print(markdown(capture_rows(o, evaluation[name])))
