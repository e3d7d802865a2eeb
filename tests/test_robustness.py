"""Robustness of the envs as a library (issue 8 §3, §5, §6, §7): headless rendering, bad scene values
rejected naming the field, why an episode ended, MuJoCo's warnings in info, pickling, gym.make rollouts."""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import rollout

import coop_envs  # noqa: F401 - registers the envs
from coop_envs import mjwarnings
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError

HEADLESS = """
import os, warnings
import gymnasium as gym
import coop_envs
from gymnasium.utils.env_checker import check_env
backend = os.environ["MUJOCO_GL"]
env = gym.make("CoopImpedance-v1", render_mode="rgb_array")
env.reset(seed=0)
image = env.render()
assert image.shape == (480, 640, 3) and image.std() > 10.0, image.std()
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    human = gym.make("CoopImpedance-v1", render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
assert any("no display" in str(w.message) for w in caught)
check_env(gym.make("CoopImpedance-v1").unwrapped)  # default arguments: re-makes and renders every mode
print("ok", backend)
"""


def test_headless_rendering_picks_a_backend_and_check_env_passes() -> None:
    """With no display and MUJOCO_GL unset, importing coop_envs picks EGL or OSMesa: rgb_array renders a real
    image, human mode warns and renders offscreen, and Gymnasium's check_env with defaults passes."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL",
                                                          "PYOPENGL_PLATFORM")}
    result = subprocess.run([sys.executable, "-c", HEADLESS], env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split() in (["ok", "egl"], ["ok", "osmesa"])


def test_render_fps_is_the_step_rate() -> None:
    """render_fps is one frame per step (1/dt for the env, the decision rate for the residual env), so
    RecordVideo writes real time."""
    env = CoopImpedanceEnv(scene_overrides={"timestep": 0.0005})
    assert env.metadata["render_fps"] == 2000 and CoopImpedanceEnv.metadata["render_fps"] == 1000
    residual = CoopImpedanceResidualEnv({"decision_hz": 100.0})
    assert residual.metadata["render_fps"] == 100.0
    assert "rgb_array" in residual.metadata["render_modes"]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"object": {"mass": math.inf}}, r"object\.mass: expected a finite number, got inf"),
        ({"wall": {"stiffness": math.inf}}, r"wall\.stiffness: expected a finite number, got inf"),
        ({"object": {"mass": math.nan}}, r"object\.mass: expected a finite number, got nan"),
        ({"object": {"mass": -1.0}}, r"object: mass: expected a positive number, got -1\.0"),
        ({"gravity": [math.nan, 0.0, 0.0]}, r"gravity\[0\]: expected a finite number, got nan"),
        ({"timestep": 1e-9}, r"timestep: expected at least 1e-05 s, got 1e-09"),
        ({"timestep": 1.0}, r"timestep: expected at most weld\.solref\[0\] / 2 = 0\.001 s .*got 1\.0"),
    ],
)
def test_bad_scene_values_are_rejected_naming_the_field(overrides: dict, message: str) -> None:
    """Non-finite masses and stiffnesses and a timestep too long for the welds are rejected, naming the field."""
    with pytest.raises(ConfigError, match=message):
        CoopImpedanceEnv(scene_overrides=overrides)


@pytest.mark.parametrize(("size", "field"), [({"width": 0}, "width"), ({"height": 10_000}, "height"),
                                              ({"width": 2.5}, "width")])
def test_bad_image_size_is_rejected_at_construction(size: dict, field: str) -> None:
    """width / height outside 1 .. the offscreen buffer are rejected when the env is made, not at the first render."""
    with pytest.raises(ConfigError, match=rf"^{field}: expected an integer from 1 to \d+ px"):
        CoopImpedanceEnv(render_mode="rgb_array", **size)


def test_termination_reason_names_the_failed_limit() -> None:
    """Zero torques let the arms drop the object: the episode ends with the reason of the first limit it
    crossed, consistent with info; steps before carry an empty reason."""
    env = CoopImpedanceEnv()
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    reasons = []
    while True:
        _, _, terminated, truncated, info = env.step(zero)
        reasons.append(info["termination_reason"])
        if terminated or truncated:
            break
    assert terminated and set(reasons[:-1]) == {""}
    assert reasons[-1] in ("damage", "position_error", "rotation_error")
    if reasons[-1] == "position_error":
        assert info["position_error"] > env.limits.max_position_error


def test_truncation_reason_is_time_limit() -> None:
    """A full residual-env episode of the cascade alone ends truncated with reason time_limit."""
    env = CoopImpedanceResidualEnv(mismatch="nominal")
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    while True:
        _, _, terminated, truncated, info = env.step(zero)
        if terminated or truncated:
            break
    assert truncated and not terminated and info["termination_reason"] == "time_limit"
    assert info["mujoco_warnings"] == ()


def test_mujoco_warnings_go_to_info_not_the_console(capfd: pytest.CaptureFixture[str]) -> None:
    """An unstable MuJoCo step's warning is collected (for info["mujoco_warnings"]) and not printed."""
    import mujoco

    mjwarnings.install()
    mjwarnings.take()
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='1'/></body>"
                                           "</worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qvel[:] = 1e300
    mujoco.mj_step(model, data)
    (message,) = mjwarnings.take()
    assert "unstable" in message and mjwarnings.take() == ()
    captured = capfd.readouterr()
    assert "unstable" not in captured.out + captured.err


@pytest.mark.parametrize("make", [lambda: CoopImpedanceResidualEnv(mismatch="stiff_wall"),
                                  lambda: CoopImpedanceEnv(render_mode="rgb_array")], ids=["residual", "env"])
def test_envs_pickle_and_continue_identically(make: Any) -> None:
    """Both envs survive plain pickle mid-episode (after a render); the copy's next steps are bit-identical."""
    env = make()
    env.reset(seed=3)
    action = np.full(env.action_space.shape, 0.1, np.float32)
    env.step(action)
    env.render()
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        a, b = env.step(action), copy.step(action)
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_rollout_accepts_an_env_from_gym_make() -> None:
    """baselines.evaluate.rollout runs on a gym.make env (wrappers included) like on the bare env."""
    wrapped = gym.make("CoopImpedance-v1", scenario="free_motion_internal")
    bare = CoopImpedanceEnv(scenario="free_motion_internal")
    config = load_controller_config(bare.scenario.controller)
    a = rollout(wrapped, CascadePolicy(config, 2), seed=0)
    b = rollout(bare, CascadePolicy(config, 2), seed=0)
    assert len(a.time) == len(b.time) > 0 and np.array_equal(a.internal_wrench, b.internal_wrench)


def test_atomic_write_keeps_old_content_on_error_and_uses_the_umask(tmp_path: Path) -> None:
    """atomic_path: a failed write leaves the old file and no temporary; a finished one has the mode
    a plain open() gives under the process umask (not mkstemp's 0600)."""
    from coop_envs.paths import atomic_path, atomic_write_text

    target = tmp_path / "run.json"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["run.json"]
    old = os.umask(0o022)
    try:
        atomic_write_text(target, "new")
    finally:
        os.umask(old)
    assert target.read_text() == "new" and (target.stat().st_mode & 0o777) == 0o644
