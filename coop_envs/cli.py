"""The ``coop-envs`` command line: the composition root above coop_envs, coop_envs.baselines and
coop_envs.agents (the only module that imports all three).

Every subcommand is a function ``_cmd_<name>(args) -> int`` registered in :func:`build_parser`.
The parser itself imports nothing heavy: MuJoCo, Pinocchio, Numba, torch and stable-baselines3 are
imported inside the commands, after :func:`main` has chosen a headless OpenGL backend, so
``coop-envs --help`` stays fast. Bad input ends in one line ``coop-envs CMD: error: ...`` and exit
status 2, checked before any rollout or training starts.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from coop_envs import __version__
from coop_envs.errors import CoopEnvsError
from coop_envs.paths import output_dir, output_file

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from coop_envs.env import CoopImpedanceEnv

    Policy = Callable[[NDArray[np.float32]], NDArray[np.float32]]

ARM_MODELS_WITH_JOINTS = ("philips", "panda", "ur5")  # coop_envs.params.ARM_MODELS minus "ideal"
# coop_envs.agents.record.RECORD_POLICIES (the classical controllers), checked by a test
RECORD_POLICIES = ("cascade", "cascade_pi", "cascade_fid", "cascade_pi_fid", "cascade_mfid", "cascade_pi_mfid")

DEFAULT_SCENARIO = "wall_all_loops"  # the env's default (coop_envs.env.DEFAULT_SCENARIO), checked by a test
_PEAK_TORQUE_HELP = (
    "also print, for each scenario run on Philips arms (or --arm-model), the peak joint torque (N m) and the minimum "
    "manipulability over its commanded motion: reference IK on a 10 ms grid, joint velocities and "
    "accelerations by finite differences, tau = M qdd + C qd + g + J^T h_i with h = G^+ w_o + h_Id, "
    "w_o the object wrench the commanded motion, contact force and disturbance need. Open loop: the "
    "object is assumed on its command and the wall force equal to its command "
    "(see coop_envs.reference_demand)"
)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line, ``PROG: error: MESSAGE``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# --- argument types: argparse turns their ArgumentTypeError into "argument --x: MESSAGE" -----------
# Upper bounds, so that no count runs without end or allocates beyond memory (an --episodes of 1e20
# overflowed the progress bar; a --steps of 1e23 timed forever).
SEED_MAX = 2**31 - 1  # SB3 seeds NumPy's legacy generator (< 2**32) with seed + env index
EPISODES_MAX = 1_000_000
VECTOR_ENVS_MAX = 256  # bench --vector-envs
BENCH_STEPS_MAX = 1_000_000  # [physics steps] per row and repeat (a bench holds one float per step)
REPEATS_MAX = 100
TIMESTEPS_MAX = 10**12  # [env decisions]
PIXELS_MAX = 16384  # [px]; the scene's offscreen buffer bounds it further
SECONDS_MAX = 600.0  # [s] of a rendered rollout (a video keeps every frame in memory)
FPS_MAX = 1000.0  # [1/s]: one frame per 1 ms physics step
SEGMENTS_MAX = 1000  # oracle --segments: actions searched per draw, each the action's size


def int_in(low: int, high: int) -> Callable[[str], int]:
    """The argument type of an integer from ``low`` to ``high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer from {low} to {high}, got {text!r}")
        return value

    return parse


def float_in(high: float) -> Callable[[str], float]:
    """The argument type of a number > 0 and <= ``high``."""

    def parse(text: str) -> float:
        value = positive_float(text)
        if value > high:
            raise argparse.ArgumentTypeError(f"expected a positive number up to {high:g}, got {text!r}")
        return value

    return parse


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def sigma_or_off(text: str) -> float:
    """A number > 0 (finite), or ``off`` (math.inf: an envelope that never triggers)."""
    return math.inf if text == "off" else positive_float(text)


# --- commands -------------------------------------------------------------------------------------
def _uses_ideal_arms(controller: str) -> bool:
    """The report's scenarios (controller configs ``ideal_*``) are meant for ideal end-effectors."""
    return controller.startswith("ideal")


def _cmd_scenarios(args: argparse.Namespace) -> int:
    """Print every scenario's name and description, optionally with its reference-motion demand."""
    from coop_envs.scenarios import list_scenarios, load_scenario

    scenarios = list_scenarios()
    if not scenarios:
        raise CoopEnvsError("no scenario configs found (is the package installed with its data?)")
    width = max(map(len, scenarios))
    if not args.peak_torque and args.arm_model is None:
        for name, description in scenarios.items():
            print(f"{name:<{width}}  {description}")
        return 0

    from coop_envs.config import replace_nested
    from coop_envs.params import load_scene
    from coop_envs.reference_demand import reference_demand
    from coop_envs.robots import layout_overrides
    from coop_envs.scene import action_scale

    scene = load_scene()
    if args.arm_model is not None:
        scene = replace_nested(scene, layout_overrides(args.arm_model, scene.n_arms), "--arm-model")
    limits = action_scale(scene)
    head = f"{'peak torque [N m]':>17}  {'min manipulability':>18}  {'peak / limit':>12}"
    print(f"{'scenario':<{width}}  {head}  description")
    for name, description in scenarios.items():
        config = load_scenario(name)
        if _uses_ideal_arms(config.controller):
            cells = f"{'-':>17}  {'-':>18}  {'-':>12}"
        else:
            demand = reference_demand(scene, config)
            ratio = demand.peak_torque_ratio(limits)
            cells = f"{demand.peak_torque:>17.3f}  {demand.min_manipulability:>18.4f}  {ratio:>12.3f}"
        print(f"{name:<{width}}  {cells}  {description}")
    return 0


def _policy(name: str, env: CoopImpedanceEnv) -> Policy:
    """The action function of policy ``name`` for ``env``: ``zero``, or ``cascade`` (the scenario's own
    controller config: the cascade, or the ideal-arm impedance controller for ``ideal_*`` configs)."""
    import numpy as np

    if name == "zero":
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        return lambda obs: zero
    from coop_envs.baselines.commands import make_policy

    policy = make_policy(env.scenario.controller, env.scene)
    policy.reset()
    return policy.act


def _frame_writer(suffix: str) -> Callable[[Path, list[NDArray[np.uint8]], float], None]:
    """A function writing frames (uint8 RGB) to ``.png`` (the last frame) or ``.gif`` (Pillow), or to
    ``.mp4`` (imageio + imageio-ffmpeg, checked here so that a missing backend fails before the rollout).
    """
    if suffix in (".png", ".gif"):
        from PIL import Image

        def write_pil(path: Path, frames: list[NDArray[np.uint8]], fps: float) -> None:
            if suffix == ".png":
                Image.fromarray(frames[-1]).save(path)
                return
            images = [Image.fromarray(f) for f in frames]
            images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)

        return write_pil
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401 - imageio's MP4 backend
    except ImportError as exc:
        raise CoopEnvsError(
            "writing MP4 needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg "
            "(or write a .gif or .png instead)"
        ) from exc

    def write_mp4(path: Path, frames: list[NDArray[np.uint8]], fps: float) -> None:
        imageio.mimsave(path, frames, fps=fps)

    return write_mp4


def _cmd_render(args: argparse.Namespace) -> int:
    """Roll out a policy on a scenario and write the last frame (PNG) or a video (GIF, MP4)."""
    out = output_file(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4", ".gif"):
        raise CoopEnvsError(f"--out: expected a .png, .mp4 or .gif file, got {out.name!r}")
    write = _frame_writer(suffix)
    video = suffix != ".png"

    from coop_envs.env import CoopImpedanceEnv

    _check_scenario(args.scenario)
    ideal = _uses_ideal_arms(_scenario_controller(args.scenario))
    if ideal and args.arm_model is not None:
        raise CoopEnvsError(f"--arm-model: scenario {args.scenario!r} runs on ideal end-effectors")
    env = CoopImpedanceEnv(scenario=args.scenario, render_mode="rgb_array", width=args.width, height=args.height,
                           arm_model="ideal" if ideal else args.arm_model)
    try:
        act = _policy(args.policy, env)
        duration = env.scenario.duration if args.duration is None else args.duration
        n_steps = max(round(duration / env.dt), 1)
        every = max(round(1.0 / (args.fps * env.dt)), 1)
        obs, _ = env.reset(seed=args.seed)
        frames = [env.render()] if video else []
        for k in range(1, n_steps + 1):
            obs, _, terminated, truncated, info = env.step(act(obs))
            done = terminated or truncated
            if video and (k % every == 0 or done):
                frames.append(env.render())
            if done:
                print(f"episode ended at t = {info['time']:.3f} s: {info['termination_reason']}")
                break
        if not video:
            frames = [env.render()]
        write(out, frames, args.fps)
    finally:
        env.close()
    print(f"wrote {out}")
    return 0


def _check_scenario(name: str) -> None:
    """Raise (UnknownNameError / ConfigError) unless ``name`` is a stored scenario or a valid YAML file."""
    from coop_envs.scenarios import load_scenario

    load_scenario(name)


def _scenario_controller(name: str) -> str:
    from coop_envs.scenarios import load_scenario

    return load_scenario(name).controller


def _check_controller(name: str) -> None:
    """Raise unless ``name`` is a loadable controller config (cascade, or ideal_*)."""
    from coop_envs.baselines.commands import load_any_controller

    load_any_controller(name)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    """``evaluate``: the cascade (default) or a trained residual agent; every input checked first."""
    if args.scenario is not None:
        _check_scenario(args.scenario)
    if args.controller is not None:
        _check_controller(args.controller)
    if args.policy == "residual":
        from coop_envs.agents.evaluate import (
            ZERO_RESIDUAL,
            agent_env_config,
            check_mismatches,
            cmd_evaluate_agent,
            resolve_model,
            run_config,
        )

        if args.model is None:
            args.model = ZERO_RESIDUAL
            print(f"--model not given: evaluating the zero residual ({ZERO_RESIDUAL!r}: the cascade through the "
                  "residual env, no trained agent)")
        elif args.model != ZERO_RESIDUAL:
            args.model = str(resolve_model(args.model))
        if args.fallback_sigma is not None and (args.model == ZERO_RESIDUAL or not run_config(args.model).normalize):
            raise CoopEnvsError("--fallback-sigma: expected an agent trained with normalize: true (its statistics "
                                f"are the envelope), got {args.model}")
        agent_env_config(args.model, args.arm_model, args.variant)  # the agent's arms and variant (raises for others)
        check_mismatches(args.mismatch)
        args.out = output_dir(args.out)
        return cmd_evaluate_agent(args)
    if args.model is not None:
        raise CoopEnvsError("--model: only used with --policy residual")
    if args.fallback_sigma is not None:
        raise CoopEnvsError("--fallback-sigma: only used with --policy residual")
    from coop_envs.baselines.commands import cmd_evaluate

    args.variant = args.variant or "robust"
    args.out = output_dir(args.out)
    return cmd_evaluate(args)


def _cmd_oracle(args: argparse.Namespace) -> int:
    """``oracle``: the best constant residual per held-out draw (coop_envs.agents.oracle)."""
    if args.scenario is not None:
        _check_scenario(args.scenario)
    try:
        import cma  # noqa: F401 - the oracle's CMA-ES
    except ImportError as exc:
        raise CoopEnvsError("the oracle needs the cma package: pip install 'coop-envs[oracle]'") from exc
    from coop_envs.agents.evaluate import ZERO_RESIDUAL, agent_env_config, check_mismatches, resolve_model

    if args.model != ZERO_RESIDUAL:
        args.model = str(resolve_model(args.model))
    agent_env_config(args.model)
    check_mismatches(args.mismatch)
    args.out = output_dir(args.out)
    from coop_envs.agents.oracle import cmd_oracle

    return cmd_oracle(args)


def _cmd_compare(args: argparse.Namespace) -> int:
    """``compare``: overlay controller configs on one scenario."""
    _check_scenario(args.scenario)
    for c in args.configs:
        _check_controller(c)
    from coop_envs.baselines.commands import cmd_compare

    args.variant = args.variant or "robust"
    args.out = output_dir(args.out)
    return cmd_compare(args)


def _cmd_robustness(args: argparse.Namespace) -> int:
    """``robustness``: torque margins and friction dose of the cascade variants."""
    _check_scenario(args.scenario)
    if args.controller is not None:
        _check_controller(args.controller)
    from coop_envs.baselines.robustness import cmd_robustness

    args.out = output_dir(args.out)
    return cmd_robustness(args)


def _cmd_bench(args: argparse.Namespace) -> int:
    """``bench``: timings as ratios to raw mj_step."""
    if args.json is not None:
        args.json = output_file(args.json, "--json")
    from coop_envs.agents.bench import cmd_bench

    return cmd_bench(args)


def _cmd_distill(args: argparse.Namespace) -> int:
    """``distill``: a teacher into a deployable student (coop_envs.agents.rma)."""
    from coop_envs.agents.rma import cmd_distill

    return cmd_distill(args)


def _cmd_train(args: argparse.Namespace) -> int:
    """``train``: a residual (or from-scratch) agent with stable-baselines3."""
    from coop_envs.agents.train import cmd_train

    return cmd_train(args)


def _cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: train + evaluate a grid/search of agents on Ray Tune (coop_envs.agents.sweep)."""
    from coop_envs.agents.sweep import cmd_sweep

    if args.out is not None:
        args.out = str(output_dir(args.out))
    return cmd_sweep(args)


def _cmd_experiment(args: argparse.Namespace) -> int:
    """``experiment``: one of the experiments the documentation cites (coop_envs.agents.experiments)."""
    from coop_envs.agents.experiments import run_experiment

    return run_experiment(args.name, args.args)


def _cmd_record(args: argparse.Namespace) -> int:
    """``record``: a Minari dataset of a classical controller (coop_envs.agents.record)."""
    _check_scenario(args.scenario)
    if _uses_ideal_arms(_scenario_controller(args.scenario)):
        raise CoopEnvsError(f"--scenario: expected a scenario for arms with joints, got {args.scenario!r} "
                            "(ideal end-effectors)")
    if args.controller is not None:
        _check_controller(args.controller)
    from coop_envs.agents.evaluate import check_mismatches
    from coop_envs.agents.record import check_output, record

    check_mismatches([args.mismatch])
    out = Path(args.out)
    check_output(out)  # a new directory named as a Minari id
    output_dir(out.parent)
    dataset = record(args.policy, args.scenario, args.mismatch, args.episodes, args.seed, out,
                     args.arm_model or "philips", args.controller, progress=True)
    print(f"wrote {out}: {dataset.total_episodes} episodes, {dataset.total_steps} steps (Minari dataset "
          f"{dataset.id!r}; load it with minari.MinariDataset({str(out / 'data')!r}))")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    """``study allocator``: the report's null-space vs allocator study."""
    from coop_envs.baselines.allocator_study import run_study_command

    args.out = output_dir(args.out)
    return run_study_command(args)


# --- the parser -------------------------------------------------------------------------------------
# The cascade's variants (coop_envs.baselines.config.VARIANTS) and the robustness study's one-option
# ablations (coop_envs.baselines.robustness.ABLATIONS), spelled here so that --help imports no baseline;
# tests/test_cli.py checks that they are the library's.
CASCADE_VARIANTS = ("robust", "thesis", "robust-consistent", "robust-contact-ff")
ROBUSTNESS_ABLATIONS = ("robust-no-log", "robust-no-floor", "robust-no-bound", "robust-plain-floor")


def _add_variant(p: argparse.ArgumentParser) -> None:
    p.add_argument("--variant", choices=CASCADE_VARIANTS, default=None,
                   help="the cascade's variant: robust (default; log-map orientation error, joint-space floor, "
                        "bounded internal reference), thesis (the thesis-literal loops), robust-consistent or "
                        "robust-contact-ff (docs/robust_base.md); with --policy residual only for --model zero "
                        "(agent and every baseline on that variant; a trained agent's base is its run's)")


def _add_seed(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--seed", type=int_in(0, SEED_MAX), default=0, help=f"{what} (default %(default)s)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered (imports nothing heavy)."""
    parser = _Parser(
        prog="coop-envs",
        description="Cooperative-manipulation environments: scenarios, the cascade baseline, residual RL.",
    )
    parser.add_argument("--version", action="version", version=f"coop-envs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("scenarios", help="list the scenarios", description="List the scenarios.")
    p.add_argument("--peak-torque", action="store_true", help=_PEAK_TORQUE_HELP)
    p.add_argument(
        "--arm-model",
        choices=ARM_MODELS_WITH_JOINTS,
        default=None,
        help="print the reference-motion demand (as --peak-torque, with peak torque / limit) for these arms; "
        "panda and ur5 need the [robots] extra",
    )
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser(
        "render",
        help="render a rollout to PNG / MP4 / GIF",
        description=(
            "Roll out a policy on a scenario. FILE.png gets the last frame; FILE.mp4 a video (needs "
            "pip install imageio imageio-ffmpeg); FILE.gif an animated GIF (Pillow). Headless: with "
            "MUJOCO_GL unset the env picks EGL, then OSMesa."
        ),
    )
    p.add_argument("--scenario", required=True, help="scenario name (see `coop-envs scenarios`) or YAML path")
    p.add_argument("--out", required=True, metavar="FILE", help="output file: .png, .mp4 or .gif")
    p.add_argument("--policy", choices=("zero", "cascade"), default="zero",
                   help="zero torques, or the scenario's own controller (default %(default)s)")
    p.add_argument("--fps", type=float_in(FPS_MAX), default=30.0, help="video frame rate [1/s] (default %(default)s)")
    p.add_argument("--duration", type=float_in(SECONDS_MAX), default=None, metavar="S",
                   help="seconds to simulate (default: the scenario's)")
    p.add_argument("--width", type=int_in(1, PIXELS_MAX), default=640, help="image width [px] (default %(default)s)")
    p.add_argument("--height", type=int_in(1, PIXELS_MAX), default=480, help="image height [px] (default %(default)s)")
    _add_seed(p, "reset seed")
    p.add_argument("--arm-model", choices=ARM_MODELS_WITH_JOINTS, default=None,
                   help="the arms (default: the scene's, Philips); panda and ur5 need the [robots] extra")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser(
        "evaluate",
        help="run the cascade baseline (or a trained agent) on a scenario, print and save metrics",
        description=(
            "Evaluate the cascade on a scenario (metrics table, metrics.json, timeseries.npz, figure.png), "
            "or with --policy residual a trained agent against the classical baselines on the same held-out "
            "episodes of each --mismatch: per metric the interquartile mean and the mean with 95% bootstrap "
            "CIs, the probability of improvement on paired episodes, early-end and settling rates "
            "(evaluation.json, one figure per mismatch; docs/statistics.md)."
        ),
    )
    p.add_argument("--scenario", default=None,
                   help=f"scenario name (see `coop-envs scenarios`) or YAML path (default {DEFAULT_SCENARIO}; "
                        "residual: the agent's training scenario)")
    p.add_argument("--policy", default="cascade", choices=["cascade", "residual"],
                   help="cascade (default), or residual: a trained agent (--model) against the cascade")
    p.add_argument("--model", default=None, metavar="NAME_OR_PATH",
                   help="residual: a shipped agent's name (residual_mfid_ppo_fallback: the recommended residual "
                        "agent; scratch_ppo: the from-scratch baseline; both trained on Philips arms) or a "
                        "model.zip of coop-envs train, whose run's config.yaml "
                        "sets the env; or 'zero' (default): "
                        "the zero residual on the default residual env, for any --arm-model")
    p.add_argument("--mismatch", nargs="+", default=["randomized_heldout"], metavar="NAME",
                   help="residual: mismatch config name(s) or YAML path(s) (configs/mismatch/; default "
                        "randomized_heldout); held-out episodes")
    p.add_argument("--controller", default=None,
                   help="controller config name or YAML path (default: the scenario's; residual: the agent's base)")
    p.add_argument("--episodes", type=int_in(1, EPISODES_MAX), default=1,
                   help="episodes (per mismatch; default %(default)s)")
    _add_seed(p, "cascade: the episode's reset seed; residual: episode k uses the held-out reset seed "
                 "100000 + seed + k (training never uses seeds that high)")
    p.add_argument("--out", default="out/evaluate", metavar="DIR", help="output directory (default %(default)s)")
    p.add_argument("--arm-model", choices=ARM_MODELS_WITH_JOINTS, default=None,
                   help="the arms (default: the scene's, Philips); panda and ur5 need the [robots] extra")
    p.add_argument("--fallback-sigma", type=sigma_or_off, default=None, metavar="SIGMA|off",
                   help="residual: the base alone at decisions whose observation leaves SIGMA standard deviations "
                        "of the training statistics (default: the run's fallback_sigma; off: never)")
    _add_variant(p)
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser(
        "oracle",
        help="upper bound of a residual action space: the best constant residual per held-out draw",
        description=(
            "For each held-out draw of each --mismatch (the plants of `coop-envs evaluate --policy residual` "
            "with the same --seed), search the residual action space of --model for the constant action with "
            "the lowest whole-episode contact-force + internal-wrench error (or --segments piecewise-constant "
            "schedule; CMA-ES, --budget episodes per draw, "
            "the zero residual first); beside it the per-draw best classical baseline. Prints a table per "
            "mismatch type and writes oracle.json (coop_envs.agents.oracle). Needs the [oracle] extra."
        ),
    )
    p.add_argument("--model", default="residual_mfid_ppo_fallback", metavar="NAME_OR_PATH",
                   help="the agent whose action space (its run's env config) is searched: a shipped agent's name, "
                        "a model.zip, or 'zero' (the default residual env) (default %(default)s)")
    p.add_argument("--mismatch", nargs="+", default=["randomized_heldout"], metavar="NAME",
                   help="mismatch config name(s) or YAML path(s) (default %(default)s)")
    p.add_argument("--episodes", type=int_in(1, EPISODES_MAX), default=6,
                   help="draws per mismatch (default %(default)s)")
    _add_seed(p, "draw k is the plant of held-out reset seed 100000 + seed + k, as in evaluate")
    p.add_argument("--budget", type=int_in(1, EPISODES_MAX), default=24,
                   help="episodes per draw, the zero residual included (default %(default)s)")
    p.add_argument("--sigma0", type=positive_float, default=0.3,
                   help="CMA-ES initial step (actions in [-1, 1]; default %(default)s)")
    p.add_argument("--segments", type=int_in(1, SEGMENTS_MAX), default=1,
                   help="a piecewise-constant schedule: this many equal time segments, one action each "
                        "(default %(default)s: a constant action)")
    p.add_argument("--scenario", default=None, help="scenario name or YAML path (default: the agent's)")
    p.add_argument("--setpoint-channels", nargs="+", default=None, metavar="CHANNEL",
                   choices=("pose", "internal", "gains", "wall", "friction"),
                   help="widen / change the action space: these setpoint channels (default: the agent's)")
    p.add_argument("--no-gating", action="store_true",
                   help="the wall channels act from the first decision (default: the agent's gating)")
    p.add_argument("--out", default="out/oracle", metavar="DIR", help="output directory (default %(default)s)")
    p.set_defaults(func=_cmd_oracle)

    p = sub.add_parser("compare", help="overlay controller configs on one scenario",
                       description="Run several controller configs on one scenario; compare.json and compare.png.")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help="scenario name or YAML path (default %(default)s)")
    p.add_argument("--configs", nargs="+", required=True, metavar="CONTROLLER",
                   help="controller config names or YAML paths (configs/controllers/)")
    _add_seed(p, "reset seed")
    p.add_argument("--out", default="out/compare", metavar="DIR", help="output directory (default %(default)s)")
    p.add_argument("--arm-model", choices=ARM_MODELS_WITH_JOINTS, default=None,
                   help="the arms (default: the scene's, Philips); panda and ur5 need the [robots] extra")
    _add_variant(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "robustness",
        help="the cascade's margins against unmodelled joint torques and friction (thesis vs robust)",
        description=(
            "Per joint of every arm, the largest constant unmodelled torque (both signs) the cascade survives "
            "on a scenario, the plant joint friction at which it breaks and the largest uniform motor gain error "
            "(1 +- e) it survives, by bisection; for the "
            "thesis-literal and the robust variant (coop_envs.baselines.robustness). Writes robustness.json."
        ),
    )
    p.add_argument("--scenario", default="wall_all_loops", help="scenario name or YAML path (default %(default)s)")
    p.add_argument("--controller", default=None, help="controller config (default: the scenario's)")
    p.add_argument("--variant", nargs="+", choices=(*CASCADE_VARIANTS, *ROBUSTNESS_ABLATIONS),
                   default=["thesis", "robust"],
                   help="controller variants: thesis, robust, robust-consistent, robust-contact-ff "
                        "(docs/robust_base.md), or robust "
                        "with one option returned to the thesis's (robust-no-log, robust-no-floor, robust-no-bound), "
                        "or robust-consistent with the plain floor (robust-plain-floor) (default: thesis robust)")
    p.add_argument("--max-torque", type=positive_float, default=5.0, metavar="NM",
                   help="largest torque tried [N m] (default %(default)s)")
    p.add_argument("--max-damping", type=positive_float, default=2.0, metavar="B",
                   help="largest joint friction tried [N m s/rad] (default %(default)s)")
    p.add_argument("--tol", type=positive_float, default=0.01, help="bisection tolerance (default %(default)s)")
    _add_seed(p, "reset seed")
    p.add_argument("--arm-model", choices=ARM_MODELS_WITH_JOINTS, default=None,
                   help="the arms (default: the scene's, Philips); panda and ur5 need the [robots] extra")
    p.add_argument("--out", default="out/robustness", metavar="DIR", help="output directory (default %(default)s)")
    p.set_defaults(func=_cmd_robustness)

    p = sub.add_parser(
        "bench",
        help="time mj_step, env.step, the cascade and the residual env (ratios to mj_step)",
        description="Time raw mj_step, env.step, the cascade and the residual env, in separate processes "
                    "(thread CPU clock); print ratios to mj_step (coop_envs.agents.bench).",
    )
    p.add_argument("--steps", type=int_in(1, BENCH_STEPS_MAX), default=2000,
                   help="physics steps per row and repeat (default %(default)s)")
    p.add_argument("--repeats", type=int_in(1, REPEATS_MAX), default=3,
                   help="separate processes per path (default %(default)s)")
    p.add_argument("--arm-model", default=None, choices=ARM_MODELS_WITH_JOINTS,
                   help="time this arm pair (default: the default scene's)")
    p.add_argument("--path", choices=("both", "fast", "reference"), default="both",
                   help="which env path(s) to time: the compiled fast path, the reference, or both (default both)")
    p.add_argument("--train-decisions", type=int_in(0, TIMESTEPS_MAX), default=0, metavar="D",
                   help="also time short training runs of D decisions, with and without validation (default 0: off)")
    p.add_argument("--train-config", default="residual_mfid_ppo_fallback", metavar="NAME|YAML",
                   help="the training config of those runs (default %(default)s, the committed agent's)")
    p.add_argument("--vector-envs", type=int_in(0, VECTOR_ENVS_MAX), default=0, metavar="N",
                   help="also time the native vector env of N residual envs against N in a DummyVecEnv, "
                        "with PPO inference (default 0: off)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the flat results to this JSON file")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser(
        "train",
        help="train a residual (or from-scratch) agent with stable-baselines3",
        description=(
            "Train an agent on the residual env from a training config (its env section over "
            "CoopImpedanceResidual-v1's defaults; env.reward_baseline: none is v2's reward). Ctrl-C / SIGTERM stop "
            "training and save model.zip, run.json and a checkpoint."
        ),
    )
    p.add_argument("--config", required=True, help="training config: a name (configs/train/NAME.yaml) or YAML path")
    p.add_argument("--seed", type=int_in(0, SEED_MAX), default=None, help="overrides the config's seed")
    p.add_argument("--out", default=None, metavar="DIR", help="run directory (default out/train/NAME/seed_S)")
    p.add_argument("--resume", default=None, metavar="CHECKPOINT",
                   help="continue the run in --out from this checkpoint .zip (its checkpoints/ or model.zip)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--total-timesteps", type=int_in(1, TIMESTEPS_MAX), default=None,
                   help="overrides the config's budget (env decisions)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser(
        "distill",
        help="distil a teacher (role: teacher, sees the plant's parameters) into a deployable student",
        description=(
            "Rapid Motor Adaptation's second phase: DAgger on the teacher's training mix; the student sees the "
            "deployable observation (with its history window) only and regresses the teacher's actions. "
            "Writes DIR/model.zip (loadable by evaluate --policy residual), config.yaml, distill.json."
        ),
    )
    p.add_argument("--teacher", required=True, metavar="MODEL",
                   help="model.zip of a coop-envs train run with role: teacher")
    p.add_argument("--out", required=True, metavar="DIR", help="the student's run directory")
    p.add_argument("--iterations", type=int_in(1, 100), default=4, help="DAgger iterations (default %(default)s)")
    p.add_argument("--decisions-per-iteration", type=int_in(1, TIMESTEPS_MAX), default=2048, metavar="M",
                   help="env decisions collected per iteration (default %(default)s)")
    p.add_argument("--epochs", type=int_in(1, 1000), default=30,
                   help="regression passes per iteration (default %(default)s)")
    p.add_argument("--seed", type=int_in(0, 89_000), default=1000,
                   help="first training seed of the rollouts (default %(default)s)")
    p.set_defaults(func=_cmd_distill)

    p = sub.add_parser(
        "record",
        help="record a classical controller's episodes as a Minari dataset (offline RL, imitation)",
        description=(
            "Record episodes of a classical controller on CoopImpedanceResidual-v2 (the from-scratch action: "
            "the whole joint torque, one decision per physics step) as a Minari dataset: observations, actions, "
            "rewards, terminations, truncations and infos, with the env's spec (dataset.recover_environment()). "
            "Needs the [datasets] extra."
        ),
    )
    p.add_argument("--policy", choices=RECORD_POLICIES, default="cascade",
                   help="the classical controller (default %(default)s)")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help="scenario name or YAML path (default %(default)s)")
    p.add_argument("--mismatch", default="nominal", metavar="NAME",
                   help="the plant: mismatch config name or YAML path (configs/mismatch/; default %(default)s); "
                        "a randomized one draws each episode's plant from its seed")
    p.add_argument("--controller", default=None,
                   help="controller config the adaptive parts are added to (default: the scenario's)")
    p.add_argument("--episodes", type=int_in(1, EPISODES_MAX), default=10, help="episodes (default %(default)s)")
    _add_seed(p, "first episode's reset seed; episode k uses seed + k")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the new dataset directory, named NAME-vVERSION (its Minari id), e.g. out/wall-cascade-v0")
    p.add_argument("--arm-model", choices=ARM_MODELS_WITH_JOINTS, default=None,
                   help="the arms (default: the scene's, Philips); panda and ur5 need the [robots] extra")
    p.set_defaults(func=_cmd_record)

    p = sub.add_parser("study", help="run a study", description="Run a study and write its results.")
    studies = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    a = studies.add_parser(
        "allocator",
        help="null-space approach vs internal-force allocator (the report)",
        description=(
            "Run the report scenarios for N = 2 and 4 ideal manipulators with both approaches; write "
            "study.json, study.md and figures (settling time, peak deviation, THD of the internal wrench)."
        ),
    )
    a.add_argument("--out", default="out/allocator_study", metavar="DIR", help="output directory (default %(default)s)")
    a.add_argument("--horizon", type=positive_float, default=None, metavar="S",
                   help="seconds per run (default: each scenario's full duration)")
    a.add_argument("--path", choices=("fused", "python", "numpy"), default="fused",
                   help="fused: the compiled controller inside the compiled env loop (default); python: the "
                   "Python loop of env.step with the same compiled controller (bit-identical); numpy: the "
                   "Python loop with the controller's numpy implementation (the reference, equal to round-off)")
    a.set_defaults(func=_cmd_study)

    p = sub.add_parser(
        "sweep",
        help="train + evaluate a grid/search of agents on Ray Tune",
        description=(
            "Run a sweep of training runs with their held-out evaluation on Ray Tune, embedded on this "
            "machine or on a cluster (--address auto / ray://host:port). Needs the [sweep] extra."
        ),
    )
    p.add_argument("--config", required=True, help="sweep config: NAME of configs/sweep/NAME.yaml or a YAML path")
    p.add_argument("--address", default=None, help="Ray cluster to attach to: auto or ray://host:port "
                   "(default: start Ray embedded on this machine)")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default out/sweep/NAME)")
    p.add_argument("--resume", action="store_true", help="continue the interrupted sweep in --out")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser(
        "experiment",
        help="run one of the experiments the documentation cites",
        description=(
            "Run an experiment the documentation cites: it varies one suspected cause and prints a Markdown "
            "table. Without NAME: list them, grouped by what they isolate. Arguments after NAME go to the "
            "experiment (`coop-envs experiment NAME --help`)."
        ),
    )
    p.add_argument("name", nargs="?", default=None, metavar="NAME", help="the experiment (omit to list them)")
    p.add_argument("args", nargs=argparse.REMAINDER, metavar="ARGS", help="the experiment's own arguments")
    p.set_defaults(func=_cmd_experiment)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``coop-envs``; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.command != "scenarios" and not (args.command == "experiment" and args.name is None):
        # every other command runs the compiled controller
        from coop_envs.jit import announce_compilation

        announce_compilation()
    try:
        return int(args.func(args))
    except CoopEnvsError as exc:
        print(f"coop-envs {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _run() -> Any:
    sys.exit(main())


if __name__ == "__main__":
    _run()
