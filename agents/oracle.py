"""An upper bound before learning: the best the residual action space can do on each held-out draw.

``coop-envs oracle [--model NAME_OR_PATH|zero] --mismatch NAME... --episodes N --seed S --budget K
--out DIR`` takes, for each mismatch config, the draws (plants) of the held-out episodes that
``coop-envs evaluate --seed S --episodes N`` runs (reset seeds ``HELD_OUT_SEED_BASE + S + k``), and
for each draw searches the agent's residual action space (its run's ``ResidualEnvConfig``: base
controller, ``residual`` and ``setpoint_channels``, gating) for the **constant** action (held over
the whole episode; with ``--segments S`` a piecewise-constant schedule, one action per S equal
time segments) that minimises the whole-episode error :func:`objective` on that very plant:
CMA-ES (the ``cma`` package, bounds [-1, 1], started at the zero residual with step ``sigma0``)
with ``K`` episodes per draw, the first of them the zero residual (the base alone), so that the
oracle is never worse than the base. It sees the plant only through the episodes it scores (an
upper bound, not a controller); a learner sees less, and may vary its action with the state,
which the bound does not. ``--setpoint-channels`` / ``--no-gating`` widen the action space (which channels,
from the first decision) to ask how much a wider authority could add.

Beside it, on the same seeds: every classical baseline of ``coop-envs evaluate``
(:data:`~coop_envs.agents.evaluate.DEFAULT_BASELINES`), and per draw the best of them by the same
objective (``best classical``). Gains are 1 - sum over draws of the error / the base's sum (the
ratio of means, > 0 = lower error than the base), per mismatch config and, for a randomized one,
per mismatch group active in the draws (a draw with several active groups counts in each).
``oracle.json`` holds every draw; the table is printed.

Never tune or train on the held-out draws: the bound says how much a learner could add, per
mismatch type, and is not a target to fit.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from coop_envs.agents.evaluate import (
    DEFAULT_BASELINES,
    PRIMARY_METRICS,
    baseline_envs,
    check_mismatches,
    episode,
    episode_scorer,
    evaluation_env_config,
    held_out_seeds,
    zero_policy,
)
from coop_envs.agents.fallback import Act
from coop_envs.agents.mismatch import GROUPS, MismatchConfig, PlantMismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.stats import iqm
from numpy.typing import NDArray

from coop_envs.errors import ConfigError

FORCE, WRENCH = PRIMARY_METRICS  # the whole-episode contact-force and internal-wrench RMS errors


def objective(metrics: dict[str, float], base: dict[str, float]) -> float:
    """The oracle's cost of an episode: the mean of its whole-episode contact-force and
    internal-wrench RMS errors, each relative to the base's on the same draw (1 = the base's; a
    metric whose base error is 0 counts its error relative to 1 N)."""
    return 0.5 * sum(metrics[m] / (base[m] if base[m] > 0 else 1.0) for m in PRIMARY_METRICS)


def plant_groups(plant: PlantMismatch) -> tuple[str, ...]:
    """The mismatch groups (:data:`~coop_envs.agents.mismatch.GROUPS`) in which ``plant`` differs from the nominal."""
    nominal = PlantMismatch()
    active = {
        "object_mass": plant.object_mass is not None,
        "link_mass_factor": plant.link_mass_factor != nominal.link_mass_factor,
        "friction": plant.joint_damping != 0 or plant.joint_frictionloss != 0,
        "sensor": plant.sensor_noise != nominal.sensor_noise,
        "wall_stiffness": plant.wall_stiffness is not None,
        "actuator_gain_error": bool(plant.actuator_gain),
        "sensor_delay_steps": plant.sensor_delay_steps != 0,
        "grasp_offset": bool(plant.grasp_offset),
    }
    return tuple(g for g in GROUPS if active[g])


def schedule_policy(actions: NDArray[np.float64], decisions: int) -> Act:
    """The action function of a piecewise-constant schedule for one episode of ``decisions``
    decisions: ``actions`` (segments, n) held in turn over equal shares of the decisions (one
    segment: a constant action). Counts its calls, so a fresh one is needed per episode."""
    table = np.asarray(actions, np.float32)
    calls = [0]

    def act(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        k = min(calls[0] * len(table) // decisions, len(table) - 1)
        calls[0] += 1
        return table[k]

    return act


@dataclass(frozen=True)
class OracleSearch:
    """CMA-ES over the piecewise-constant residual schedules of a residual env (see the module
    docstring): ``budget`` episodes per draw (the zero residual first), initial step ``sigma0``
    (actions in [-1, 1]), ``segments`` equal time segments with one action each (1: a constant)."""

    budget: int = 24
    sigma0: float = 0.3
    segments: int = 1

    def __post_init__(self) -> None:
        if self.budget < 1:
            raise ConfigError(f"budget: expected >= 1 episode per draw, got {self.budget}")
        if not 0 < self.sigma0 <= 1:
            raise ConfigError(f"sigma0: expected a step in (0, 1], got {self.sigma0}")
        if self.segments < 1:
            raise ConfigError(f"segments: expected >= 1, got {self.segments}")

    def run(self, env: CoopImpedanceResidualEnv, seed: int) -> dict[str, Any]:
        """The best constant action on the draw of reset seed ``seed``: its action, metrics and cost,
        the base's (zero residual) metrics, the episodes used and the draw's mismatch groups.
        Deterministic for a seed (CMA-ES seeded by it)."""
        import cma

        score = episode_scorer(env)
        shape = (self.segments, env.action_space.shape[0])

        def run(x: NDArray[np.float64]) -> dict[str, float]:
            return score(episode(env, schedule_policy(x.reshape(shape), env.decisions_per_episode), seed))

        zero = np.zeros(shape[0] * shape[1])
        base = run(zero)
        groups = plant_groups(env.plant)
        best = {"action": zero, "metrics": base, "cost": objective(base, base)}
        used = 1
        if self.budget > 1:
            if zero.size < 2:
                raise ConfigError(f"oracle: expected an action space of >= 2 entries (CMA-ES), got {zero.size}")
            es = cma.CMAEvolutionStrategy(zero, self.sigma0, {
                "bounds": [-1.0, 1.0], "seed": seed + 1, "maxfevals": self.budget - 1, "verbose": -9,
            })
            while not es.stop() and used < self.budget:
                xs = es.ask()[: self.budget - used]
                costs = []
                for x in xs:
                    x = np.clip(x, -1.0, 1.0)
                    m = run(x)
                    cost = objective(m, base)
                    costs.append(cost)
                    if cost < best["cost"]:
                        best = {"action": x, "metrics": m, "cost": cost}
                used += len(xs)
                if len(xs) < es.popsize:
                    break
                es.tell(xs, costs)
        return {"seed": seed, "groups": list(groups), "base": base, "episodes": used,
                "action": best["action"].reshape(shape).tolist(), "oracle": best["metrics"], "cost": best["cost"]}


def gain(values: list[float], base: list[float]) -> float:
    """1 - sum(values) / sum(base) (NaN without base error)."""
    total = float(np.sum(base))
    return 1.0 - float(np.sum(values)) / total if total > 0 else float("nan")


def iqm_gain(values: list[float], base: list[float]) -> float:
    """The IQM over draws of the per-draw gain 1 - value / base (draws without base error left out)."""
    v, b = np.asarray(values, float), np.asarray(base, float)
    ok = b > 0
    return float(iqm(1.0 - v[ok] / b[ok])) if ok.any() else float("nan")


def draw_subsets(name: str, draws: list[dict[str, Any]], randomized: bool) -> list[tuple[str, list[dict[str, Any]]]]:
    """The rows of a table, (label, draws): all draws of config ``name`` and, when ``randomized``, the
    draws in which each mismatch group is active (in :data:`GROUPS` order, groups of no draw left out)
    and the draws with none active ("nominal draw")."""
    subsets = [(name, draws)]
    if randomized:
        for g in GROUPS:
            members = [d for d in draws if g in d["groups"]]
            if members:
                subsets.append((f"  with {g}", members))
        nominal = [d for d in draws if not d["groups"]]
        if nominal:
            subsets.append(("  nominal draw", nominal))
    return subsets


def table_rows(name: str, draws: list[dict[str, Any]], randomized: bool) -> list[dict[str, Any]]:
    """The table of one mismatch config, one row per :func:`draw_subsets` subset."""
    rows = []
    for label, ds in draw_subsets(name, draws, randomized):
        row: dict[str, Any] = {"type": label, "draws": len(ds)}
        for short, m in (("contact_force", FORCE), ("internal_wrench", WRENCH)):
            base = [d["base"][m] for d in ds]
            oracle, classical = [d["oracle"][m] for d in ds], [d["classical"][d["best_classical"]][m] for d in ds]
            row[f"base_{short}"] = float(np.mean(base))
            row[f"oracle_gain_{short}"] = gain(oracle, base)
            row[f"classical_gain_{short}"] = gain(classical, base)
            row[f"oracle_iqm_gain_{short}"] = iqm_gain(oracle, base)
            row[f"classical_iqm_gain_{short}"] = iqm_gain(classical, base)
        row["ended_early"] = {k: int(sum(d[k]["terminated"] for d in ds)) for k in ("base", "oracle")} | {
            "best_classical": int(sum(d["classical"][d["best_classical"]]["terminated"] for d in ds))}
        rows.append(row)
    return rows


def run_oracle(
    model: str, mismatch: MismatchConfig, episodes: int, seed: int, search: OracleSearch, *,
    scenario: str | None = None, setpoint_channels: tuple[str, ...] | None = None, gating: bool | None = None,
    baselines: tuple[str, ...] = DEFAULT_BASELINES,
) -> dict[str, Any]:
    """The oracle (``search``) and the classical baselines on the held-out draws of ``mismatch``, in
    the action space of ``model`` (a model path or ``zero``: the default residual
    env), optionally widened (``setpoint_channels``, ``gating``); the document of oracle.json."""
    from tqdm import tqdm

    config = residual_space(evaluation_env_config(model, scenario), setpoint_channels, gating)
    env = CoopImpedanceResidualEnv(config, mismatch=mismatch, record=True)
    classical = baseline_envs(config, mismatch, baselines)
    scorers = {name: episode_scorer(e) for name, e in classical.items()}
    draws = []
    for s in tqdm(held_out_seeds(seed, episodes), desc=f"{mismatch.name} / oracle", unit="draw"):
        d = search.run(env, s)
        d["classical"] = {name: scorers[name](episode(e, zero_policy(e.action_space.shape), s))
                          for name, e in classical.items()}
        d["best_classical"] = min(d["classical"], key=lambda n: objective(d["classical"][n], d["base"]))
        draws.append(d)
    return {
        "name": mismatch.name, "scenario": env.scenario.name, "base": config.base, "residual": config.residual,
        "setpoint_channels": list(config.setpoint_channels), "gating": config.gating,
        "action_size": int(env.action_space.shape[0]), "budget": search.budget, "sigma0": search.sigma0,
        "segments": search.segments,
        "table": table_rows(mismatch.name, draws, mismatch.randomized), "draws": draws,
    }


def residual_space(
    config: ResidualEnvConfig, setpoint_channels: tuple[str, ...] | None, gating: bool | None
) -> ResidualEnvConfig:
    """``config`` with its setpoint channels / gating replaced (None: as they are)."""
    if setpoint_channels is not None:
        config = dataclasses.replace(config, residual="setpoint", setpoint_channels=setpoint_channels)
    if gating is not None:
        config = dataclasses.replace(config, gating=gating)
    return config


def print_table(doc: dict[str, Any]) -> None:
    """The per-mismatch-type table of one oracle document (gains in %, > 0 = lower error than the base)."""
    print(f"\n== oracle: {doc['name']} / {doc['scenario']}, base {doc['base']}, {doc['residual']} "
          f"{doc['setpoint_channels']} (gating {'on' if doc['gating'] else 'off'}), {doc['action_size']} "
          f"actions x {doc['segments']} constant segment(s), budget {doc['budget']} episodes per draw ==")
    print("whole-episode RMS errors (CF contact force, IW internal wrench); gain % = 1 - sum(error) / sum(base "
          "error), in () the IQM over draws of the per-draw gain; early ends: base / oracle / best classical")
    print(f"{'mismatch type':<30}{'draws':>6}{'base CF [N]':>12}{'base IW [N]':>12}{'oracle CF %':>16}"
          f"{'oracle IW %':>16}{'classical CF %':>16}{'classical IW %':>16}{'early ends':>12}")
    for r in doc["table"]:
        e = r["ended_early"]
        cells = "".join(f"{100 * r[f'{who}_gain_{m}']:>+7.1f} ({100 * r[f'{who}_iqm_gain_{m}']:+5.1f})"
                        for who in ("oracle", "classical") for m in ("contact_force", "internal_wrench"))
        print(f"{r['type']:<30}{r['draws']:>6}{r['base_contact_force']:>12.4g}{r['base_internal_wrench']:>12.4g}"
              f"{cells}{e['base']:>5} /{e['oracle']:>2} /{e['best_classical']:>2}")


def cmd_oracle(args: Any) -> int:
    """``coop-envs oracle``: oracle.json in ``args.out`` and the table per mismatch config."""
    search = OracleSearch(budget=args.budget, sigma0=args.sigma0, segments=args.segments)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    channels = tuple(args.setpoint_channels) if args.setpoint_channels is not None else None
    docs = {}
    for mm in check_mismatches(args.mismatch):
        doc = run_oracle(args.model, mm, args.episodes, args.seed, search, scenario=args.scenario,
                         setpoint_channels=channels, gating=False if args.no_gating else None)
        print_table(doc)
        docs[mm.name] = doc
    path = out / "oracle.json"
    path.write_text(json.dumps({"model": str(args.model), "seed": args.seed, "episodes": args.episodes,
                                "mismatches": docs}, indent=2, allow_nan=True))
    print(f"wrote {path}")
    return 0

