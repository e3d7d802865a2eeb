"""Property-based fuzzing (hypothesis) of every input boundary: actions of every dtype, shape and
magnitude; gym.make keyword arguments and scene overrides; mismatch, scenario and controller YAML
files; CLI arguments. Every case ends in a clean error (the package's ``CoopEnvsError`` saying what
was expected) or a valid result (finite observations and rewards), never another exception or a
silent NaN.

The example budget is fixed per test; the ``ci`` profile (the default) derandomises the examples, so
every run checks the same cases; ``HYPOTHESIS_PROFILE=dev`` draws new ones each run.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml
from coop_envs.agents.mismatch import load_mismatch
from coop_envs.baselines.config import load_controller_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from coop_envs.cli import build_parser, main
from coop_envs.config import CONFIG_ROOT
from coop_envs.env import ACTION_KINDS, CoopImpedanceEnv
from coop_envs.errors import CoopEnvsError
from coop_envs.scenarios import list_scenarios, load_scenario

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.register_profile("dev", parent=settings.get_profile("ci"), derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.integers(min_value=-(2**70), max_value=2**70),
)
JUNK = st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=8), st.lists(NUMBERS, max_size=4),
                 st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))


def _assert_clean(exc: BaseException) -> None:
    """A clean refusal: the package's own error, saying what it expected."""
    assert isinstance(exc, CoopEnvsError), f"{type(exc).__name__}: {exc}"
    assert "expected" in str(exc) or "unknown" in str(exc) or "not found" in str(exc), str(exc)


def _assert_valid_step(out: tuple[Any, ...], shape: tuple[int, ...]) -> None:
    obs, reward, terminated, truncated, info = out
    assert obs.shape == shape and obs.dtype == np.float32 and np.isfinite(obs).all()
    assert math.isfinite(reward) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert all(math.isfinite(v) for v in info["reward_terms"].values())


# --- actions ----------------------------------------------------------------------------------
DTYPES = st.one_of(hnp.floating_dtypes(sizes=(16, 32, 64)), hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(),
                   hnp.complex_number_dtypes(), hnp.boolean_dtypes(), hnp.datetime64_dtypes(),
                   st.just(np.dtype("U3")), st.just(np.dtype(object)))


def _actions(shape: tuple[int, ...]) -> st.SearchStrategy[Any]:
    """Arrays of every dtype, of the action's shape or another, with every magnitude (NaN and inf too),
    small in-range float32 ones (the common valid case), and non-arrays."""
    shapes = st.one_of(st.just(shape), hnp.array_shapes(min_dims=0, max_dims=3, max_side=shape[0] + 1))
    in_range = hnp.arrays(np.float32, shape, elements=st.floats(-1.5, 1.5, width=32))
    return st.one_of(hnp.arrays(DTYPES, shapes), in_range, in_range.map(lambda a: a.astype(complex)),
                     in_range.map(lambda a: a > 0), in_range.map(list), JUNK)


def _fuzz_actions(env: gym.Env, action: Any) -> None:
    if env.unwrapped._needs_reset:
        env.reset(seed=0)
    a = np.asarray(action) if not isinstance(action, dict | str) else None
    try:
        out = env.step(action)
    except CoopEnvsError as exc:
        _assert_clean(exc)
        assert not env.unwrapped._needs_reset  # a refused action leaves the episode running
        return
    assert a is not None and a.dtype.kind in ACTION_KINDS and a.shape == env.action_space.shape
    assert np.isfinite(a.astype(float)).all(), "a non-finite action was accepted"
    _assert_valid_step(out, env.observation_space.shape)


@pytest.fixture(scope="module")
def base_env() -> gym.Env:
    env = gym.make("CoopImpedance-v1").unwrapped
    env.reset(seed=0)
    return env


@pytest.fixture(scope="module")
def residual_env() -> gym.Env:
    env = gym.make("CoopImpedanceResidual-v1").unwrapped
    env.reset(seed=0)
    return env


@settings(max_examples=250)
@given(data=st.data())
def test_base_env_actions(base_env: gym.Env, data: st.DataObject) -> None:
    """CoopImpedance-v1 refuses complex, boolean, non-numeric, wrong-shape and non-finite actions with
    InvalidActionError and steps on every real finite one (clipped) to a finite observation."""
    _fuzz_actions(base_env, data.draw(_actions(base_env.action_space.shape)))


@settings(max_examples=60)
@given(data=st.data())
def test_residual_env_actions(residual_env: gym.Env, data: st.DataObject) -> None:
    """CoopImpedanceResidual-v1: the same rule."""
    _fuzz_actions(residual_env, data.draw(_actions(residual_env.action_space.shape)))


# --- gym.make keyword arguments and scene overrides -----------------------------------------------
SCENE_OVERRIDES = st.fixed_dictionaries({}, optional={
    "gravity": st.lists(NUMBERS, min_size=2, max_size=4),
    "timestep": st.one_of(NUMBERS, st.floats(1e-9, 1e-2)),
    "object": st.fixed_dictionaries({}, optional={"mass": NUMBERS, "radius": st.one_of(NUMBERS, st.floats(0.01, 1))}),
    "wall": st.fixed_dictionaries({}, optional={"stiffness": NUMBERS, "damping": NUMBERS, "position": NUMBERS,
                                                "model": st.sampled_from(["linear", "hunt_crossley", "x"])}),
    "arm": st.fixed_dictionaries({}, optional={"joint_damping": NUMBERS, "mass_factor": NUMBERS}),
    "integrator": st.sampled_from(["Euler", "RK4", "implicitfast", "bogus"]),
    "no_such_field": JUNK,
})
MAKE_KWARGS = st.fixed_dictionaries({}, optional={
    "scenario": st.one_of(st.sampled_from(sorted(list_scenarios())), st.text(max_size=8), JUNK),
    "n_arms": st.one_of(st.integers(-2, 8), JUNK),
    "arm_model": st.one_of(st.sampled_from(["philips", "ideal", "bogus"]), JUNK),
    "width": st.one_of(st.integers(-5, 5000), JUNK),
    # a str or None: Gymnasium's gym.make reads render_mode itself before the env sees it
    "render_mode": st.sampled_from([None, "rgb_array", "depth", ""]),
    "sensor_noise": st.one_of(st.fixed_dictionaries({}, optional={
        "force_std": NUMBERS, "delay_steps": st.one_of(st.integers(-1, 10**12), JUNK),
        "force_bias": st.lists(NUMBERS, min_size=3, max_size=3), "mocap_position_std": NUMBERS}), JUNK),
    "limits": st.one_of(st.fixed_dictionaries({}, optional={"max_position_error": NUMBERS}), JUNK),
    "reward_weights": st.one_of(st.fixed_dictionaries({}, optional={"pose": NUMBERS, "bogus": NUMBERS}), JUNK),
    "scene_overrides": st.one_of(SCENE_OVERRIDES, JUNK),
})


@settings(max_examples=40)
@given(kwargs=MAKE_KWARGS)
def test_make_kwargs_and_scene_overrides(kwargs: dict[str, Any]) -> None:
    """gym.make("CoopImpedance-v1", **kwargs) either refuses the arguments with the package's error, or
    builds an env whose reset and first steps are finite (no silent NaN from a parameter)."""
    try:
        env = gym.make("CoopImpedance-v1", **kwargs)
        obs, _ = env.reset(seed=0)
    except CoopEnvsError as exc:
        _assert_clean(exc)
        return
    assert np.isfinite(obs).all()
    for _ in range(3):
        out = env.step(np.zeros(env.action_space.shape, np.float32))
        _assert_valid_step(out, env.observation_space.shape)
        if out[2] or out[3]:
            break
    env.close()


# --- YAML configs -----------------------------------------------------------------------------------
def _mutations(base: dict[str, Any]) -> st.SearchStrategy[Any]:
    """``base`` with a key replaced by junk, removed, or an unknown key added; or a non-mapping document."""
    keys = sorted(base)
    replace = st.tuples(st.sampled_from(keys), JUNK).map(lambda kv: {**base, kv[0]: kv[1]})
    drop = st.sampled_from(keys).map(lambda k: {key: v for key, v in base.items() if key != k})
    add = st.tuples(st.text(min_size=1, max_size=6), JUNK).map(lambda kv: {**base, kv[0]: kv[1]})
    return st.one_of(replace, drop, add, JUNK)


def _write(tmp: Path, name: str, document: Any, raw: str | None) -> Path:
    path = tmp / f"{name}.yaml"
    path.write_text(raw if raw is not None else yaml.safe_dump(document))
    return path


def _load_or_refuse(load: Any, path: Path) -> Any:
    try:
        return load(path)
    except CoopEnvsError as exc:
        _assert_clean(exc)
        return None


@settings(max_examples=60)
@given(data=st.data(), raw=st.one_of(st.none(), st.text(max_size=40)))
def test_yaml_configs(tmp_path_factory: pytest.TempPathFactory, data: st.DataObject, raw: str | None) -> None:
    """Mutated mismatch, scenario and controller YAML files (or arbitrary text) load or are refused by
    name; an accepted scenario gives an env with a finite first step."""
    tmp = tmp_path_factory.mktemp("yaml")
    kind = data.draw(st.sampled_from(["mismatch", "scenarios", "controllers"]))
    name = {"mismatch": "heavy_object", "scenarios": "wall_all_loops", "controllers": "all_loops"}[kind]
    base = yaml.safe_load((CONFIG_ROOT / kind / f"{name}.yaml").read_text())
    path = _write(tmp, name, data.draw(_mutations(base)), raw)
    load = {"mismatch": load_mismatch, "scenarios": load_scenario, "controllers": load_controller_config}[kind]
    config = _load_or_refuse(load, path)
    if kind == "scenarios" and config is not None:
        try:
            env = CoopImpedanceEnv(scenario=path)
        except CoopEnvsError as exc:
            _assert_clean(exc)
            return
        obs, _ = env.reset(seed=0)
        assert np.isfinite(obs).all()
        _assert_valid_step(env.step(np.zeros(env.action_space.shape, np.float32)), env.observation_space.shape)


# --- CLI arguments ------------------------------------------------------------------------------------
COMMANDS = ["scenarios", "render", "evaluate", "compare", "bench", "train", "distill", "record", "sweep", "study"]
OPTIONS = ["--scenario", "--policy", "--episodes", "--seed", "--out", "--steps", "--repeats", "--fps", "--duration",
           "--width", "--height", "--arm-model", "--mismatch", "--controller", "--config", "--address",
           "--total-timesteps", "--fallback-sigma", "--json", "--configs", "--horizon", "--path", "--model",
           "--teacher", "--iterations", "--decisions-per-iteration", "--epochs"]
VALUES = st.one_of(st.integers(-(2**80), 2**80).map(str), st.floats().map(str), st.text(max_size=10),
                   st.sampled_from(["nan", "inf", "-1", "0", "1e400", "off", "cascade", "residual", "", "--"]))


@settings(max_examples=300)
@given(argv=st.lists(st.one_of(st.sampled_from(COMMANDS), st.sampled_from(OPTIONS), VALUES), max_size=6))
def test_cli_parser(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """Any argument list parses or exits with status 2 and one `coop-envs...: error:` line."""
    try:
        build_parser().parse_args(argv)
    except SystemExit as exc:
        err = capsys.readouterr().err.strip()
        assert exc.code == 2 or (exc.code == 0 and not err), (exc.code, err)
        if exc.code == 2:
            assert len(err.splitlines()) == 1 and err.startswith("coop-envs") and ": error: " in err, err


BAD_NAMES = st.text(min_size=1, max_size=12).filter(lambda s: s not in list_scenarios() and not Path(s).exists()
                                                    and not s.startswith("-"))


@settings(max_examples=40)
@given(command=st.sampled_from(["evaluate", "render", "compare", "record"]), name=BAD_NAMES,
       option=st.sampled_from(["--scenario", "--controller", "--mismatch"]))
def test_cli_bad_names_are_one_line(tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str],
                                    command: str, name: str, option: str) -> None:
    """Unknown scenario, controller and mismatch names (any text) end every command in one error line,
    exit 2, before any rollout."""
    out = tmp_path_factory.mktemp("cli") / ("x-v0" if command == "record" else "out.png")
    required = {"render": ["--scenario", "wall_all_loops"], "compare": ["--configs", "all_loops"]}.get(command, [])
    if command == "compare" and option == "--controller":
        option = "--configs"
    if (command, option) in {("render", "--controller"), ("render", "--mismatch"), ("compare", "--mismatch"),
                             ("evaluate", "--mismatch")}:
        option = "--scenario"
    argv = [command, *required, option, name, "--out", str(out)]
    try:
        status = main(argv)
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and err and err[-1].startswith(f"coop-envs {command}: error:"), (argv, err)
