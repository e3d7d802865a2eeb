"""Tests of the coop-envs command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from coop_envs.cli import main
from coop_envs.scenarios import list_scenarios


def test_scenarios_lists_every_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    """`coop-envs scenarios` prints all 15 scenario names, each with its description."""
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    scenarios = list_scenarios()
    assert len(scenarios) == 15 == len(lines)
    for line, (name, description) in zip(lines, scenarios.items(), strict=True):
        assert line.split()[0] == name and line.endswith(description)
    assert len({line.index(description) for line, description in zip(lines, scenarios.values(), strict=True)}) == 1


def test_scenarios_peak_torque(capsys: pytest.CaptureFixture[str]) -> None:
    """`--peak-torque` gives every Philips scenario a positive peak torque within the limits and a
    positive manipulability, and marks the ideal-arm (report) scenarios."""
    assert main(["scenarios", "--peak-torque"]) == 0
    rows = {line.split()[0]: line.split()[1:3] for line in capsys.readouterr().out.splitlines()[1:]}
    assert set(rows) == set(list_scenarios())
    for name, (torque, manipulability) in rows.items():
        if name.startswith("report_"):
            assert torque == manipulability == "-"
        else:
            assert 0.1 < float(torque) < 10.0 and float(manipulability) > 0.01


def test_unknown_scenario_is_an_error(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """`render` with an unknown scenario exits with status 2 and lists the valid names."""
    assert main(["render", "--scenario", "nope", "--out", str(tmp_path / "x.png")]) == 2
    assert "valid names" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_render_writes_png(tmp_path: Path) -> None:
    """`coop-envs render` writes a non-empty, non-constant 640x480 PNG (headless, osmesa)."""
    out = tmp_path / "frame.png"
    cmd = [sys.executable, "-m", "coop_envs.cli", "render", "--scenario", "wall_all_loops", "--out", str(out)]
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    subprocess.run([*cmd, "--duration", "0.05"], check=True, capture_output=True, timeout=120, env=env)
    image = np.asarray(Image.open(out))
    assert image.shape == (480, 640, 3) and image.std() > 10.0


# --- bad input: one line `coop-envs CMD: error: ...`, exit status 2, nothing run (issue 8 §4-5) ---------
REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "agents" / "trained" / "scratch_ppo"  # a shipped PPO agent without VecNormalize


def _corrupt_model(tmp_path: Path) -> Path:
    """A run directory whose model.zip is not a zip (its config.yaml is the shipped agent's)."""
    run = tmp_path / "corrupt"
    run.mkdir()
    (run / "config.yaml").write_text((SHIPPED / "config.yaml").read_text())
    (run / "model.zip").write_bytes(b"not a zip file")
    return run / "model.zip"


def _sac_config(tmp_path: Path) -> Path:
    """The shipped from-scratch training config with SAC as its algorithm."""
    path = tmp_path / "sac.yaml"
    text = (REPO / "configs" / "train" / "scratch_ppo.yaml").read_text()
    path.write_text(text.replace("name: scratch_ppo", "name: scratch_sac").replace("algorithm: PPO", "algorithm: SAC"))
    return path


def _existing_run(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"an earlier run's model")
    return run


BAD_INPUTS = [
    (["evaluate", "--episodes", "0"],
     "coop-envs evaluate: error: argument --episodes: expected an integer from 1 to 1000000, got '0'"),
    (["evaluate", "--episodes", "99999999999999999999"],
     "coop-envs evaluate: error: argument --episodes: expected an integer from 1 to 1000000, got "
     "'99999999999999999999'"),
    (["bench", "--steps", "0"],
     "coop-envs bench: error: argument --steps: expected an integer from 1 to 1000000, got '0'"),
    (["bench", "--steps", "99999999999999999999999"],
     "coop-envs bench: error: argument --steps: expected an integer from 1 to 1000000, got '99999999999999999999999'"),
    (["render", "--scenario", "wall_all_loops", "--out", "{tmp}/x.png", "--duration", "-1"],
     "coop-envs render: error: argument --duration: expected a positive finite number, got '-1'"),
    (["render", "--scenario", "wall_all_loops", "--out", "{tmp}/x.png", "--width", "0"],
     "coop-envs render: error: argument --width: expected an integer from 1 to 16384, got '0'"),
    (["render", "--scenario", "wall_all_loops", "--out", "{tmp}/x.png", "--width", "5000"],
     "coop-envs render: error: width: expected an integer from 1 to 640 px (the scene's offscreen buffer), got 5000"),
    (["train", "--config", "scratch_ppo", "--out", "{tmp}/r", "--resume", "/nonexistent.zip"],
     "coop-envs train: error: --resume: file not found: /nonexistent.zip"),
    (["train", "--config", "{sac}", "--out", "{tmp}/r", "--resume", str(SHIPPED / "model.zip")],
     f"coop-envs train: error: --resume: {SHIPPED / 'model.zip'} holds a PPO model, but the config says SAC"),
    (["train", "--config", "scratch_ppo", "--out", "{run}"],
     "coop-envs train: error: --out: {run} already holds a run (model.zip); pass --resume CHECKPOINT to continue it "
     "or --overwrite to replace it"),
    (["train", "--config", "nope"], "coop-envs train: error: unknown training config 'nope'; valid names: ["),
    (["evaluate", "--policy", "residual", "--model", "/nonexistent.zip"],
     "coop-envs evaluate: error: --model: file not found: /nonexistent.zip"),
    (["evaluate", "--policy", "residual", "--model", "nope"],
     "coop-envs evaluate: error: --model: unknown agent 'nope' (not a file either); shipped agents: "
     "['residual_mfid_ppo_fallback', 'scratch_ppo']"),
    (["evaluate", "--policy", "residual", "--model", "{corrupt}"],
     "coop-envs evaluate: error: {corrupt}: not a stable-baselines3 model file (BadZipFile: File is not a zip file)"),
    (["evaluate", "--policy", "residual", "--model", "scratch_ppo",
      "--mismatch", "nominal", "nope", "--out", "{tmp}/e"],
     "coop-envs evaluate: error: unknown mismatch config 'nope'; valid names: ["),
    (["evaluate", "--scenario", "nope"], "coop-envs evaluate: error: unknown scenario 'nope'; valid names: ["),
    (["evaluate", "--fallback-sigma", "6"],
     "coop-envs evaluate: error: --fallback-sigma: only used with --policy residual"),
    (["evaluate", "--policy", "residual", "--model", "scratch_ppo", "--fallback-sigma", "6", "--out", "{tmp}/e"],
     "coop-envs evaluate: error: --fallback-sigma: expected an agent trained with normalize: true (its statistics "
     "are the envelope), got "),
    (["evaluate", "--policy", "residual", "--fallback-sigma", "0"],
     "coop-envs evaluate: error: argument --fallback-sigma: expected a positive finite number, got '0'"),
    (["evaluate", "--controller", "nope"],
     "coop-envs evaluate: error: unknown controller config 'nope'; valid names: ["),
    (["evaluate", "--out", "{file}"], "coop-envs evaluate: error: --out: expected a directory, got the file '{file}'"),
    (["compare", "--configs", "all_loops", "--out", "{file}/sub"],
     "coop-envs compare: error: --out: cannot write into"),
    (["study", "allocator", "--horizon", "0"],
     "coop-envs study allocator: error: argument --horizon: expected a positive finite number, got '0'"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_INPUTS, ids=[" ".join(a[:2]) + f" #{i}" for i, (a, _) in
                                                                enumerate(BAD_INPUTS)])
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each bad input of issue 8 ends in exactly one stderr line `coop-envs CMD: error: ...` and status 2,
    before any work: no output file appears and an existing run is left untouched."""
    fields = {"tmp": str(tmp_path), "run": str(_existing_run(tmp_path)), "corrupt": str(_corrupt_model(tmp_path)),
              "file": str(tmp_path / "a_file"), "sac": str(_sac_config(tmp_path))}
    (tmp_path / "a_file").write_text("")
    argv = [a.format(**fields) for a in argv]
    with pytest.raises(SystemExit) as exit_info:
        sys.exit(main(argv))
    assert exit_info.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(message.format(**fields)), lines[0]
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "e" / "evaluation.json").exists()
    assert (tmp_path / "run" / "model.zip").read_bytes() == b"an earlier run's model"
    assert not (tmp_path / "r" / "config.yaml").exists()


def test_evaluate_report_scenario_runs_on_ideal_arms(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`evaluate --scenario report_translation` (a listed scenario with an ideal_* controller) runs the
    ideal-arm impedance controller to the end and keeps the squeeze: 2500 steps, not terminated."""
    assert main(["evaluate", "--scenario", "report_translation", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["controller"] == "ideal_nullspace"
    assert doc["metrics"]["steps"] == 2500 and doc["metrics"]["terminated"] == 0
    assert doc["metrics"]["internal_force_error_final"] < 0.1  # N, of the 10 N squeeze


def test_evaluate_shipped_agent_by_name(tmp_path: Path) -> None:
    """`--model scratch_ppo` (a shipped agent's name) evaluates the packaged model: one held-out episode."""
    assert main(["evaluate", "--policy", "residual", "--model", "scratch_ppo", "--mismatch", "stiff_wall",
                 "--episodes", "1", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "evaluation.json").read_text())["stiff_wall"]
    assert doc["model"].endswith("scratch_ppo/model.zip") and doc["mismatch"] == "stiff_wall"
    assert doc["seeds"] == [100_000]


def test_every_option_has_help() -> None:
    """Every option of every subcommand (and of `study allocator`) has a help text."""
    import argparse

    from coop_envs.cli import build_parser

    def parsers(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        return [p] + [q for s in subs for child in s.choices.values() for q in parsers(child)]

    checked = 0
    for p in parsers(build_parser()):
        for action in p._actions:
            if action.option_strings and not isinstance(action, argparse._HelpAction):
                assert action.help, f"{p.prog} {action.option_strings} has no help"
                checked += 1
    assert checked > 30


def test_version() -> None:
    """`coop-envs --version` prints the installed distribution's version."""
    import importlib.metadata

    out = subprocess.run([sys.executable, "-m", "coop_envs.cli", "--version"], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    assert out.strip() == f"coop-envs {importlib.metadata.version('coop-envs')}"


def test_cli_default_scenario_is_the_envs() -> None:
    """The CLI's default scenario (kept import-free for `--help`) is the env's default."""
    from coop_envs.cli import DEFAULT_SCENARIO
    from coop_envs.env import DEFAULT_SCENARIO as ENV_DEFAULT

    assert DEFAULT_SCENARIO == ENV_DEFAULT


def test_compile_notice_on_cold_cache_only(tmp_path: Path) -> None:
    """The CLI's one-line Numba notice prints once when this package's code compiles (cold cache), never on a warm one.

    A full cold compile of the controller and env core takes minutes, so two small functions of the
    env core stand in for it (the notice fires on Numba's first compile event of ``coop_envs`` code);
    a compile outside the package prints nothing.
    """
    code = (
        "import numba\n"
        "from coop_envs.jit import announce_compilation\n"
        "announce_compilation()\n"
        "import sys\n"
        "numba.njit(lambda x: x + 1)(1)\n"  # not this package's code: no notice
        "print('foreign code compiled', file=sys.stderr, flush=True)\n"
        "from coop_envs import core\n"
        "assert core.norm3(3.0, 4.0, 0.0) == 5.0\n"
        "assert core.wall_force_value(0.5, 0.0, 0.25, 0.5, 1e3, 0.0, 1.0, 0.0, True, True) == 250.0\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    cold, warm = (subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
                  for _ in range(2))
    assert cold.stderr.count("coop-envs: compiling") == 1, cold.stderr
    assert cold.stderr.index("foreign code compiled") < cold.stderr.index("coop-envs: compiling")
    assert any((tmp_path / "numba-cache").rglob("*.nbi"))  # the cache the warm run loads
    assert "compiling" not in warm.stderr, warm.stderr


def test_cli_variant_choices_are_the_librarys() -> None:
    """The CLI spells the variants out (so that --help imports no baseline); they must be the library's."""
    from coop_envs.baselines import config, robustness

    from coop_envs import cli

    assert set(cli.CASCADE_VARIANTS) == set(config.VARIANTS)
    assert cli.ROBUSTNESS_ABLATIONS == robustness.ABLATIONS
    parser = cli.build_parser()
    for variant in config.VARIANTS:
        assert parser.parse_args(["evaluate", "--variant", variant]).variant == variant
