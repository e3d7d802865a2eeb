"""Tests of the strict YAML-to-dataclass loader (coop_envs.config) and of SceneParams validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from coop_envs.config import from_dict, load_yaml, replace_nested, to_dict
from coop_envs.errors import ConfigError
from coop_envs.params import ArmParams, SceneParams, WallParams, load_scene


def _write(tmp_path: Path, text: str) -> Path:
    """A scene YAML file in tmp_path with the given text."""
    path = tmp_path / "scene.yaml"
    path.write_text(text)
    return path


def test_default_scene_file_matches_the_defaults() -> None:
    """configs/scene/default.yaml loads to the dataclass defaults (the thesis's set-up)."""
    assert load_scene() == SceneParams()


@pytest.mark.parametrize(
    ("text", "key"),
    [("n_arm: 2\n", "n_arm"), ("wall: {stifness: 1.0e4}\n", "stifness"), ("arm: {hand: {mas: 0.2}}\n", "mas")],
)
def test_unknown_key_names_key_and_file(tmp_path: Path, text: str, key: str) -> None:
    """An unknown key, at the top or nested, is rejected naming the key, the file and the valid keys."""
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"^{path}.*unknown key '{key}'.*valid keys"):
        load_yaml(SceneParams, path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("timestep: fast\n", r"timestep: expected a number, got str 'fast'"),
        ("n_arms: 2.5\n", r"n_arms: expected int, got float 2.5"),
        ("wall: {enabled: 1}\n", r"wall.enabled: expected bool, got int 1"),
        ("wall: {model: 3}\n", r"wall.model: expected str, got int 3"),
        ("gravity: [0.0, -9.81]\n", r"gravity: expected a list of 3 items, got 2"),
        ("gravity: 9.81\n", r"gravity: expected a list, got float"),
        ("object: 0.1\n", r"object: expected a mapping for ObjectParams, got float"),
        ("arm: {torque_limit: [1, 2, 3, 4, 5, x]}\n", r"arm.torque_limit\[5\]: expected a number, got str 'x'"),
    ],
)
def test_wrong_types_are_rejected(tmp_path: Path, text: str, message: str) -> None:
    """An ill-typed value is rejected with the file, the key path, "expected ..., got ..."."""
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"^{path}\.{message}"):
        load_yaml(SceneParams, path)


def test_value_errors_name_the_file(tmp_path: Path) -> None:
    """A well-typed but invalid value is rejected naming the file and the field."""
    path = _write(tmp_path, "wall: {stiffness: -1.0}\n")
    with pytest.raises(ConfigError, match=rf"^{path}.*stiffness: expected a positive number, got -1.0"):
        load_yaml(SceneParams, path)


def test_malformed_yaml_and_missing_file(tmp_path: Path) -> None:
    """Invalid YAML and a missing file are ConfigErrors naming the file."""
    path = _write(tmp_path, "wall: {stiffness: [1.0\n")
    with pytest.raises(ConfigError, match=rf"^{path}: expected valid YAML"):
        load_yaml(SceneParams, path)
    with pytest.raises(ConfigError, match=r"config file not found: .*nowhere\.yaml"):
        load_yaml(SceneParams, tmp_path / "nowhere.yaml")


def test_partial_file_takes_defaults(tmp_path: Path) -> None:
    """Keys missing from a file take the dataclass defaults; integers are accepted as floats."""
    scene = load_yaml(SceneParams, _write(tmp_path, "object: {mass: 1}\nwall: {model: hunt_crossley}\n"))
    assert scene.object.mass == 1.0 and isinstance(scene.object.mass, float)
    assert scene.object.radius == SceneParams().object.radius
    assert scene.wall == WallParams(model="hunt_crossley")


def test_replace_nested() -> None:
    """replace_nested replaces nested fields, keeps the rest and leaves the original untouched."""
    base = SceneParams()
    new = replace_nested(base, {"wall": {"stiffness": 5e3}, "arm": {"hand": {"mass": 0.3}}, "timestep": 0.0005})
    assert new.wall.stiffness == 5e3 and new.wall.damping == base.wall.damping
    assert new.arm.hand.mass == 0.3 and new.arm.hand.com == base.arm.hand.com
    assert new.timestep == 0.0005
    assert base == SceneParams()
    assert replace_nested(base, {}) is base
    assert from_dict(SceneParams, to_dict(new)) == new  # to_dict is from_dict's inverse


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"wall": {"foo": 1.0}}, r"overrides\.wall: unknown key 'foo'"),
        ({"arm": {"hand": {"mas": 0.2}}}, r"overrides\.arm\.hand: unknown key 'mas'"),
        ({"walls": {}}, r"overrides: unknown key 'walls'"),
        ({"arm": {"torque_limit": [1.0, 2.0]}}, r"overrides\.arm\.torque_limit: expected a list of 6 items, got 2"),
        ({"wall": {"model": "soft"}}, r"model: expected 'linear' or 'hunt_crossley', got 'soft'"),
    ],
)
def test_replace_nested_rejects_bad_overrides(overrides: dict, message: str) -> None:
    """Unknown nested keys and invalid values in an override are rejected with their path."""
    with pytest.raises(ConfigError, match=message):
        replace_nested(SceneParams(), overrides)


@pytest.mark.parametrize(
    ("cls", "kwargs", "message"),
    [
        (SceneParams, {"n_arms": 1}, r"n_arms: expected 2 to 6, got 1"),
        (SceneParams, {"arm_model": "kuka"}, r"arm_model: expected one of \[.*'panda', 'ur5'\], got 'kuka'"),
        (SceneParams, {"integrator": "leapfrog"}, r"integrator: expected a MuJoCo integrator name, got 'leapfrog'"),
        (SceneParams, {"timestep": 0.0}, r"timestep: expected a positive number, got 0.0"),
        (SceneParams, {"base_positions": ((0.0, 0.21, 0.0),)}, r"base_positions: expected 2 positions, got 1"),
        (SceneParams, {"grasp_directions": ((0.0, 1.0, 0.0),)}, r"grasp_directions: expected 2 directions, got 1"),
        (WallParams, {"damping": -1.0}, r"damping: expected a non-negative number, got -1.0"),
        (ArmParams, {"torque_limit": (1.0, 2.0)}, r"torque_limit: expected 6 numbers, got 2"),
        (ArmParams, {"sensor_mass": 0.0}, r"sensor_mass: expected a positive number, got 0.0"),
    ],
)
def test_scene_params_validation(cls: type, kwargs: dict, message: str) -> None:
    """SceneParams and its parts reject invalid values with "field: expected ..., got ..."."""
    with pytest.raises(ConfigError, match=message):
        cls(**kwargs)
