"""The ``coop-envs`` command line.

Every subcommand is a function ``_cmd_<name>(args) -> int`` registered in :func:`_build_parser`;
heavy modules (MuJoCo, Pinocchio) are imported inside the commands, after :func:`main` has chosen
a headless OpenGL backend, so ``coop-envs --help`` stays fast.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from coop_envs.errors import CoopEnvsError

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import NDArray

    from coop_envs.env import CoopImpedanceEnv

    Policy = Callable[[NDArray[np.float32]], NDArray[np.float32]]

ARM_MODELS_WITH_JOINTS = ("philips", "panda", "ur5")  # coop_envs.params.ARM_MODELS minus "ideal"

_PEAK_TORQUE_HELP = (
    "also print, for each scenario run on Philips arms (or --arm-model), the peak joint torque (N m) and the minimum "
    "manipulability over its commanded motion: reference IK on a 10 ms grid, joint velocities and "
    "accelerations by finite differences, tau = M qdd + C qd + g + J^T h_i with h = G^+ w_o + h_Id, "
    "w_o the object wrench the commanded motion, contact force and disturbance need. Open loop: the "
    "object is assumed on its command and the wall force equal to its command "
    "(see coop_envs.reference_demand)"
)


def _uses_ideal_arms(controller: str) -> bool:
    """The report's scenarios (controller configs ``ideal_*``) are meant for ideal end-effectors."""
    return controller.startswith("ideal")


def _cmd_scenarios(args: argparse.Namespace) -> int:
    """Print every scenario's name and description, optionally with its reference-motion demand."""
    from coop_envs.scenarios import list_scenarios, load_scenario

    scenarios = list_scenarios()
    width = max(map(len, scenarios))
    if not args.peak_torque and args.arm_model is None:
        for name, description in scenarios.items():
            print(f"{name:<{width}}  {description}")
        return 0

    from coop_envs.config import replace_nested
    from coop_envs.params import load_scene
    from coop_envs.reference_demand import reference_demand
    from coop_envs.robots import layout_overrides

    scene = load_scene()
    if args.arm_model is not None:
        scene = replace_nested(scene, layout_overrides(args.arm_model, scene.n_arms), "--arm-model")
    limits = scene.action_scale()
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
    """The action function of policy ``name`` for ``env``: ``zero``, or ``cascade`` (the baseline with
    the scenario's own controller config)."""
    if name == "zero":
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        return lambda obs: zero
    try:
        from coop_envs.baselines.cascade import CascadePolicy
        from coop_envs.baselines.config import load_controller_config
    except ImportError as exc:
        raise CoopEnvsError(f"policy 'cascade' needs the baselines package: {exc}") from exc
    policy = CascadePolicy(load_controller_config(env.scenario.controller).for_scene(env.scene), env.n_arms)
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
    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".mp4", ".gif"):
        raise CoopEnvsError(f"--out: expected a .png, .mp4 or .gif file, got {out.name!r}")
    if args.fps <= 0:
        raise CoopEnvsError(f"--fps: expected a positive number, got {args.fps}")
    write = _frame_writer(suffix)
    video = suffix != ".png"

    from coop_envs.env import CoopImpedanceEnv

    env = CoopImpedanceEnv(scenario=args.scenario, render_mode="rgb_array", arm_model=args.arm_model)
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
                reason = "diverged" if info["diverged"] else ("ended" if truncated else "terminated")
                print(f"episode {reason} at t = {info['time']:.3f} s")
                break
        if not video:
            frames = [env.render()]
        out.parent.mkdir(parents=True, exist_ok=True)
        write(out, frames, args.fps)
    finally:
        env.close()
    print(f"wrote {out}")
    return 0


def _build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(prog="coop-envs", description="Cooperative-manipulation environments.")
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
            "pip install imageio imageio-ffmpeg); FILE.gif an animated GIF (Pillow). Headless: "
            "MUJOCO_GL defaults to osmesa when unset and there is no DISPLAY."
        ),
    )
    p.add_argument("--scenario", required=True, help="scenario name (see `coop-envs scenarios`) or YAML path")
    p.add_argument("--out", required=True, metavar="FILE", help="output file: .png, .mp4 or .gif")
    p.add_argument("--policy", choices=("zero", "cascade"), default="zero", help="zero torques, or the cascade")
    p.add_argument("--fps", type=float, default=30.0, help="video frame rate (default 30)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="reset seed (default 0)")
    p.add_argument("--arm-model", choices=ARM_MODELS_WITH_JOINTS, default=None, help="the arms (default: Philips)")
    p.set_defaults(func=_cmd_render)

    from coop_envs.baselines.commands import add_parsers as add_baseline_parsers
    from coop_envs.study import add_study_parser

    add_baseline_parsers(sub)

    from coop_envs.agents.bench import add_parser as add_bench_parser
    from coop_envs.agents.train import add_parser as add_train_parser

    add_train_parser(sub)
    add_bench_parser(sub)
    from coop_envs.agents.sweep import add_parser as add_sweep_parser

    add_sweep_parser(sub)
    add_study_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``coop-envs``; returns the exit status."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "osmesa"
    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except CoopEnvsError as exc:
        print(f"coop-envs {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
