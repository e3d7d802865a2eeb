"""Tests of the scenario layer: YAML files, analytic references and the registry."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from coop_envs.errors import ConfigError, UnknownNameError
from coop_envs.geometry import matrix_to_rotvec
from coop_envs.scenarios import (
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    ProfileComponent,
    References,
    ScenarioConfig,
    ScenarioReference,
    TranslationComponent,
    list_scenarios,
    load_scenario,
)

S_ENV = 1e4
TWO_ARMS = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
FOUR_ARMS = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, -0.1]])
EXPECTED = {
    "free_motion_motion_only", "free_motion_internal", "free_motion_gains_x10", "free_motion_stiff",
    "compression_2n", "disturbance", "wall_motion_only", "wall_motion_internal", "wall_motion_object",
    "wall_all_loops", "wall_underdamped", "report_translation", "report_rotation_step",
    "report_rotation_pt1", "report_rotation_timevariant",
}  # fmt: skip
CONTROLLERS = {
    "motion_only", "motion_internal", "motion_internal_gains_x10", "motion_internal_stiff",
    "motion_object", "all_loops", "all_loops_underdamped", "ideal_nullspace",
}  # fmt: skip
SCENARIOS = sorted(EXPECTED)


def _evaluate(ref: ScenarioReference, t: float) -> References:
    """A fresh References filled at time t."""
    out = References.allocate(ref.n_arms)
    ref.evaluate(t, out)
    return out


def _breakpoints(cfg: ScenarioConfig) -> np.ndarray:
    """Times (s) where a commanded-motion derivative may legitimately jump or kink."""
    comps: list[ProfileComponent] = [*cfg.translation, *cfg.rotation.components]
    times = [c.start for c in comps] + [c.start + c.duration for c in comps]
    if cfg.contact is not None:
        times += [cfg.contact.ramp.start, cfg.contact.ramp.start + cfg.contact.ramp.duration]
    return np.array(times)


def _smooth_times(cfg: ScenarioConfig, h: float) -> np.ndarray:
    """Many sample times within the run, at least 3h away from every breakpoint."""
    times = np.linspace(0.0, cfg.duration, 601)[1:-1] + 1.234e-4
    dist = np.abs(times[:, None] - _breakpoints(cfg)[None, :]).min(axis=1)
    return times[dist > 3 * h]


def test_default_scenario_is_stored() -> None:
    """The env's default scenario exists and commands wall contact."""
    assert load_scenario(DEFAULT_SCENARIO).contact is not None


def test_every_yaml_loads_with_matching_name() -> None:
    """Every YAML loads, its name equals its file stem, and all expected scenarios exist."""
    stems = {p.stem for p in SCENARIO_DIR.glob("*.yaml")}
    assert stems == EXPECTED
    for stem in stems:
        cfg = load_scenario(SCENARIO_DIR / f"{stem}.yaml")
        assert cfg.name == stem
        assert cfg.controller in CONTROLLERS
        assert (SCENARIO_DIR / f"{stem}.yaml").read_text().startswith("#")


def test_list_scenarios_sorted_descriptions() -> None:
    """list_scenarios maps every name to its one-line description, sorted by name."""
    listed = list_scenarios()
    assert list(listed) == SCENARIOS
    assert all(desc and "\n" not in desc for desc in listed.values())


@pytest.mark.parametrize("name", SCENARIOS)
def test_derivatives_match_finite_differences(name: str) -> None:
    """v, a, omega, omega_dot equal central differences of p, v, R, omega at many smooth times."""
    cfg = load_scenario(name)
    ref = ScenarioReference(cfg, TWO_ARMS, S_ENV)
    h = 1e-5
    for t in _smooth_times(cfg, h):
        lo, mid, hi = _evaluate(ref, t - h), _evaluate(ref, t), _evaluate(ref, t + h)
        np.testing.assert_allclose((hi.p - lo.p) / (2 * h), mid.v, atol=1e-7, err_msg=f"v at {t}")
        np.testing.assert_allclose((hi.v - lo.v) / (2 * h), mid.a, atol=1e-5, err_msg=f"a at {t}")
        w_fd = matrix_to_rotvec(hi.R @ lo.R.T) / (2 * h)
        np.testing.assert_allclose(w_fd, mid.w, atol=1e-7, err_msg=f"w at {t}")
        np.testing.assert_allclose((hi.w - lo.w) / (2 * h), mid.dw, atol=1e-5, err_msg=f"dw at {t}")


@pytest.mark.parametrize("name", SCENARIOS)
def test_rotation_orthonormal_and_bounded(name: str) -> None:
    """R stays orthonormal with det 1; the object stays within 0.15 m and 1 rad of its start."""
    cfg = load_scenario(name)
    ref = ScenarioReference(cfg, TWO_ARMS, S_ENV)
    start = _evaluate(ref, 0.0)
    for t in np.linspace(0.0, cfg.duration, 301):
        out = _evaluate(ref, t)
        np.testing.assert_allclose(out.R @ out.R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(out.R) == pytest.approx(1.0)
        assert np.linalg.norm(out.p - start.p) < 0.15
        assert np.linalg.norm(matrix_to_rotvec(out.R @ start.R.T)) < 1.0


def test_free_motion_reaches_commanded_pose() -> None:
    """Free motion ends at +0.05 m in x and z and 0.2 rad about x, at rest."""
    ref = ScenarioReference(load_scenario("free_motion_internal"), TWO_ARMS, S_ENV)
    out = _evaluate(ref, 1.0)
    np.testing.assert_allclose(out.p, [-0.35, 0.0, 0.25], atol=1e-12)
    np.testing.assert_allclose(matrix_to_rotvec(out.R), [0.2, 0.0, 0.0], atol=1e-12)
    assert not np.any(out.v) and not np.any(out.w) and not np.any(out.a) and not np.any(out.dw)


def test_velocity_step_raw_and_pt1() -> None:
    """A raw velocity step is immediate; the PT1 step follows v (1 - exp(-u/tau))."""
    raw = ScenarioReference(load_scenario("report_rotation_step"), TWO_ARMS, S_ENV)
    pt1 = ScenarioReference(load_scenario("report_rotation_pt1"), TWO_ARMS, S_ENV)
    for u in (0.01, 0.05, 0.2):
        assert _evaluate(raw, 0.5 + u).v[2] == pytest.approx(0.04)
        assert _evaluate(pt1, 0.5 + u).v[2] == pytest.approx(0.04 * (1 - np.exp(-u / 0.05)))
        assert np.linalg.norm(_evaluate(pt1, 0.5 + u).w) == pytest.approx(0.4 * (1 - np.exp(-u / 0.05)))
    assert _evaluate(pt1, 0.499).v[2] == 0.0


def test_unknown_key_names_key_and_file(tmp_path: Path) -> None:
    """An unknown (misspelled) key raises ConfigError naming the key and the file."""
    path = tmp_path / "typo.yaml"
    path.write_text("name: typo\ndescription: x\nduration: 1.0\ncontroller: motion_only\ntranslatoin: []\n")
    with pytest.raises(ConfigError, match="translatoin") as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_nested_unknown_key_and_bad_value_name_file(tmp_path: Path) -> None:
    """A nested unknown key, or a negative duration, raises ConfigError naming the file."""
    head = "name: bad\ndescription: x\nduration: 1.0\ncontroller: motion_only\n"
    path = tmp_path / "bad.yaml"
    path.write_text(head + "translation:\n  - {kind: min_jerk, duration: 0.5, amplitud: [0, 0, 1]}\n")
    with pytest.raises(ConfigError, match="amplitud") as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    path.write_text(head + "translation:\n  - {kind: min_jerk, duration: -0.5, amplitude: [0, 0, 1]}\n")
    with pytest.raises(ConfigError, match=r"expected a positive number, got -0\.5") as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_field_not_used_by_kind_rejected() -> None:
    """A field that the component's kind does not use is rejected, as is a wrong vector length."""
    with pytest.raises(ConfigError, match="pt1_time_constant"):
        TranslationComponent(kind="min_jerk", duration=0.5, pt1_time_constant=0.1)
    with pytest.raises(ConfigError, match="expected 3 numbers, got 2"):
        TranslationComponent(kind="velocity", velocity=(0.1, 0.0))


def test_name_must_match_file_stem(tmp_path: Path) -> None:
    """A YAML whose name differs from its file stem is rejected."""
    path = tmp_path / "other.yaml"
    path.write_text("name: wrong\ndescription: x\nduration: 1.0\ncontroller: motion_only\n")
    with pytest.raises(ConfigError, match="expected name 'other'"):
        load_scenario(path)


def test_unknown_name_lists_valid_names() -> None:
    """An unknown scenario name raises UnknownNameError listing the valid names."""
    with pytest.raises(UnknownNameError) as info:
        load_scenario("wall_all_loop")
    assert all(name in str(info.value) for name in EXPECTED)


def test_contact_coupling_adds_penetration() -> None:
    """Contact adds f/S_env to the commanded z once ramped, nothing before; uncoupled adds nothing."""
    cfg = load_scenario("wall_all_loops")
    ref = ScenarioReference(cfg, TWO_ARMS, 2e4)
    before, during, after = _evaluate(ref, 0.49), _evaluate(ref, 0.5025), _evaluate(ref, 1.0)
    assert not before.contact_active and not np.any(before.f_contact)
    assert during.contact_active and during.f_contact[2] == pytest.approx(2.5)
    assert during.v[2] == pytest.approx(5.0 / 0.005 / 2e4)
    assert after.contact_active
    np.testing.assert_allclose(after.f_contact, [0.0, 0.0, 5.0])
    assert after.p[2] == pytest.approx(0.3 + 5.0 / 2e4)
    uncoupled = dataclasses.replace(cfg, contact=dataclasses.replace(cfg.contact, couple_position=False))
    assert _evaluate(ScenarioReference(uncoupled, TWO_ARMS, 2e4), 1.0).p[2] == pytest.approx(0.3)


@pytest.mark.parametrize("grasp", [TWO_ARMS, FOUR_ARMS], ids=["n2", "n4"])
def test_squeeze_points_to_centre_and_is_internal(grasp: np.ndarray) -> None:
    """Each squeeze force points from its grasp point to the centre (rotating with R_c); net wrench is zero."""
    ref = ScenarioReference(load_scenario("report_rotation_step"), grasp, S_ENV)
    out = _evaluate(ref, 2.0)
    assert not np.allclose(out.R, np.eye(3))
    h = out.h_int.reshape(-1, 2, 3)
    r_world = grasp @ out.R.T
    for f, mu, r in zip(h[:, 0], h[:, 1], r_world, strict=True):
        np.testing.assert_allclose(f, -10.0 * r / np.linalg.norm(r), atol=1e-12)
        np.testing.assert_allclose(mu, 0.0, atol=1e-12)
    np.testing.assert_allclose(h[:, 0].sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(r_world, h[:, 0]).sum(axis=0) + h[:, 1].sum(axis=0), 0.0, atol=1e-12)


def test_squeeze_ramp() -> None:
    """The 2 N squeeze is zero before its ramp, 1 N halfway, 2 N after."""
    ref = ScenarioReference(load_scenario("compression_2n"), TWO_ARMS, S_ENV)
    for t, expected in ((0.1, 0.0), (0.45, 1.0), (1.0, 2.0)):
        f1 = _evaluate(ref, t).h_int[0:3]
        np.testing.assert_allclose(f1, [0.0, -expected, 0.0], atol=1e-12)


def test_per_arm_count_must_match() -> None:
    """An explicit per-arm wrench list with the wrong number of arms is rejected."""
    cfg = load_scenario("compression_2n")
    iw = dataclasses.replace(cfg.internal_wrench, per_arm=((0.0,) * 6,))
    with pytest.raises(ConfigError, match="expected 2 wrenches"):
        ScenarioReference(dataclasses.replace(cfg, internal_wrench=iw), TWO_ARMS, S_ENV)


def test_disturbance_frequencies() -> None:
    """The disturbance spectrum peaks at 2, 7 and 19 Hz, scaled 0.1/0.05/0.05 N, no moments."""
    ref = ScenarioReference(load_scenario("disturbance"), TWO_ARMS, S_ENV)
    fs, n = 1000.0, 2000
    out = References.allocate(2)
    samples = np.empty((n, 6))
    for k in range(n):
        ref.evaluate(k / fs, out)
        samples[k] = out.disturbance
    spectrum = np.abs(np.fft.rfft(samples[:, 0])) * 2 / n
    freqs = np.fft.rfftfreq(n, 1 / fs)
    peaks = freqs[np.argsort(spectrum)[-3:]]
    assert sorted(peaks) == [2.0, 7.0, 19.0]
    np.testing.assert_allclose(spectrum[np.isin(freqs, peaks)], 0.1, atol=1e-9)
    np.testing.assert_allclose(samples[:, 1:3], 0.5 * samples[:, [0, 0]], atol=1e-15)
    assert not np.any(samples[:, 3:])


def test_initial_offset_seeded() -> None:
    """The initial offset is the fixed part plus a Gaussian part reproducible from the seed."""
    cfg = load_scenario("free_motion_internal")
    fixed = dataclasses.replace(cfg.initial_offset, random_position_std=0.0, random_rotvec_std=0.0)
    ref = ScenarioReference(dataclasses.replace(cfg, initial_offset=fixed), TWO_ARMS, S_ENV)
    dp, drv = ref.initial_offset(np.random.default_rng(0))
    np.testing.assert_allclose(dp, 0.005)
    np.testing.assert_allclose(drv, 0.02)
    off = dataclasses.replace(cfg.initial_offset, random_position_std=0.01, random_rotvec_std=0.1)
    noisy = ScenarioReference(dataclasses.replace(cfg, initial_offset=off), TWO_ARMS, S_ENV)
    a, b = noisy.initial_offset(np.random.default_rng(1)), noisy.initial_offset(np.random.default_rng(1))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.allclose(a[0], 0.005)
