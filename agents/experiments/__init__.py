"""The experiments the documentation cites, as one maintained tool: ``coop-envs experiment NAME [ARGS]``.

Each experiment varies one suspected cause and prints a Markdown table (or writes its outputs); the
documentation quotes the table next to the command. :data:`EXPERIMENTS` lists them grouped by what
they isolate; ``coop-envs experiment`` without a name prints that list, ``coop-envs experiment NAME
--help`` an experiment's options. The controller experiments are those of
:mod:`coop_envs.baselines.experiments` (also ``python -m coop_envs.baselines.experiments NAME``).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from coop_envs.errors import ConfigError

GROUPS = {
    "controller": "the cascade's behaviour against the thesis (fidelity)",
    "heldout": "why held-out episodes end early, and the classical fixes",
    "learner": "what a residual learner can buy, and where it hurts",
    "robots": "the Panda and UR5 pairs",
    "training": "evaluations of trained agents: pooling seed sets",
}


@dataclass(frozen=True)
class Experiment:
    """One registered experiment: its ``group`` (a key of :data:`GROUPS`), a one-line ``summary``, and
    ``run(argv) -> exit status``."""

    name: str
    group: str
    summary: str
    run: Callable[[Sequence[str]], int]


def _baselines(name: str) -> Callable[[Sequence[str]], int]:
    def run(argv: Sequence[str]) -> int:
        from coop_envs.baselines.experiments import main

        return main([name, *argv])

    return run


def _isolation(name: str) -> Callable[[Sequence[str]], int]:
    """An experiment of :mod:`coop_envs.baselines.isolation` (no options: it prints its table)."""

    def run(argv: Sequence[str]) -> int:
        argparse.ArgumentParser(prog=f"coop-envs experiment {name}", description=EXPERIMENTS[name].summary).parse_args(
            list(argv))
        from coop_envs.baselines.isolation import ISOLATION

        print(ISOLATION[name]())
        return 0

    return run


def _module_main(module: str) -> Callable[[Sequence[str]], int]:
    def run(argv: Sequence[str]) -> int:
        importlib.import_module(f"coop_envs.agents.experiments.{module}").main(list(argv))
        return 0

    return run


def _episodes(module: str, key: str, with_models: bool) -> Callable[[Sequence[str]], int]:
    """An experiment of heldout / learner: ``--episodes N`` (and ``--model M ...``)."""

    def run(argv: Sequence[str]) -> int:
        name = key.replace("_", "-")
        p = argparse.ArgumentParser(prog=f"coop-envs experiment {name}", description=EXPERIMENTS[name].summary)
        p.add_argument("--episodes", type=int, default=3, help="episodes per row (default %(default)s)")
        if with_models:
            p.add_argument("--model", nargs="+", default=["residual_mfid_ppo_fallback"],
                           help="agents (shipped names or model.zip paths), each against its base "
                                "(default %(default)s)")
        args = p.parse_args(list(argv))
        if args.episodes < 1:
            p.error(f"--episodes: expected a positive integer, got {args.episodes}")
        mod = importlib.import_module(f"coop_envs.agents.experiments.{module}")
        if with_models:
            mod.MODEL_EXPERIMENTS[key](args.episodes, args.model)
        else:
            mod.EXPERIMENTS[key](args.episodes)
        return 0

    return run


def _registry() -> dict[str, Experiment]:
    rows = [
        ("results", "controller", "the metrics table of `coop-envs evaluate --out DIR/SCENARIO` runs (DIR)",
         _baselines("results")),
        ("internal-frame", "controller", "the internal impedance's frame law against the period-2 oscillation",
         _baselines("internal-frame")),
        ("eigen-band", "controller", "the band of eig(Lambda_i D_i^-1) along every thesis scenario",
         _baselines("eigen-band")),
        ("motion-only", "controller", "the motion-only internal force against dt, weld stiffness, rotation offset",
         _baselines("motion-only")),
        ("orderings", "controller", "the wall scenarios with each contact ramp; which thesis orderings hold",
         _baselines("orderings")),
        ("measured-form", "controller", "the object impedance's measured-force form against model and corrected",
         _baselines("measured-form")),
        ("thesis-outcomes", "controller", "which thesis statements hold, on how many seeds (--seeds N, --out PAGE)",
         _baselines("thesis-outcomes")),
    ]
    isolation = {  # coop_envs.baselines.isolation (its ISOLATION)
        "decay": "free_motion_motion_only run for 8 s: whether its internal force decays",
        "motion-factors": "the motion-only internal force against each suspected factor alone",
        "wall-shortfall": "the wall scenarios at dt 0.25 ms: the contact-force shortfall against dt",
        "ramp": "wall_all_loops with each controller and contact ramp, the ramp duration varied alone",
        "first-step": "the peak internal moment and when it happens (free_motion_internal, _stiff)",
        "reset": "the v0 and v1 reset: acceleration and internal moment at t = 0, the settle's cost",
        "grasp-axis": "the motion-only internal wrench against the welds' stretch and twist, one factor per row",
        "settling-loops": "critical against underdamped object impedance with each loop's speed varied (5 seeds)",
    }
    rows += [(name, "controller", summary, _isolation(name)) for name, summary in isolation.items()]
    heldout = {
        "types": "base controllers on each single held-out mismatch type and both mixes",
        "attribution": "held-out draws that end early, re-run with one mismatch group removed at a time",
        "compensation": "1 kHz joint-friction compensation with true, wrong or identified (b, c)",
        "adaptive": "the classical adaptive baselines on nominal, joint_friction and the held-out mix",
        "fid_sensitivity": "cascade_fid's dead zone and forgetting factor varied",
        "gains": "held-out draws that still end early, re-run with the actuator gains divided out",
        "no_contact": "held-out draws that never touch the wall, and the same with nominal links",
        "mass_compensation": "cascade_mfid's link-mass compensation: bound, dead zone, shared vs consensus",
    }
    rows += [(k.replace("_", "-"), "heldout", v, _episodes("heldout", k, False)) for k, v in heldout.items()]
    learner = {
        "calibrate": ("the harm of an unneeded constant action per action space (the L1 penalty)", False),
        "headroom": ("every constant wall action: a plant-aware oracle and the best constant", False),
        "extrapolation": ("agents on single walls beyond the training range, with and without fallback", True),
        "fallback": ("the fallback's sigma from off to 4: errors and fraction of decisions in fallback", True),
        "mean_rms": ("agent / base ratios of the per-step errors' mean, RMS and 99th percentile", True),
    }
    rows += [(k.replace("_", "-"), "learner", v, _episodes("learner", k, m)) for k, (v, m) in learner.items()]
    rows.append(("oracle-capture", "learner", "the share of the oracle's gain an agent captures on the same draws",
                 _module_main("oracle_capture")))
    rows += [
        ("robots-table", "robots", "the cascade's metrics per robot pair (Philips, Panda, UR5)",
         _module_main("robots_table")),
        ("model-crosscheck", "robots", "Pinocchio against MuJoCo: M, bias, J, Jdot qd; the wall's stiffness",
         _module_main("model_crosscheck")),
        ("pool", "training", "pool several `evaluate --policy residual` runs: agent vs every baseline, 95% CIs",
         _module_main("pool")),
    ]
    return {name: Experiment(name, group, summary, run) for name, group, summary, run in rows}


EXPERIMENTS: dict[str, Experiment] = _registry()


def listing() -> str:
    """The registered experiments, grouped (what ``coop-envs experiment`` prints)."""
    out = []
    for group, what in GROUPS.items():
        out.append(f"{group}: {what}")
        out += [f"  {e.name:<18} {e.summary}" for e in EXPERIMENTS.values() if e.group == group]
    return "\n".join(out)


def run_experiment(name: str | None, argv: Sequence[str]) -> int:
    """Run experiment ``name`` with its own arguments ``argv``; without a name print :func:`listing`."""
    if name is None:
        print(listing())
        return 0
    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {name!r}; valid names: {sorted(EXPERIMENTS)}")
    return EXPERIMENTS[name].run(argv)
