"""Tests of the coop-envs command line."""

from __future__ import annotations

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
