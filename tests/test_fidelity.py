"""Controller and simulation fidelity (issue 10): internal impedance in the hand's frame, the
measured-force forms of the object impedance, and their mechanisms."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import Rollout
from coop_envs.baselines.experiments import (
    THESIS_SCENARIOS,
    Case,
    build,
    contact_ramp,
    desired_object_lag,
    dominant_frequency,
    eigen_band,
    nyquist_amplitude,
    run,
)

from coop_envs.config import from_dict
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.params import load_scene
from coop_envs.reference_demand import reference_demand
from coop_envs.scenarios import ScenarioConfig, load_scenario

SETTLED = slice(-500, None)  # last 0.5 s at 1 kHz


def _long(seconds: float) -> Callable[[ScenarioConfig], ScenarioConfig]:
    """A scenario edit that sets the episode length (s)."""
    return lambda sc: dataclasses.replace(sc, duration=seconds)


@functools.cache
def _run(case: Case) -> tuple[dict[str, Any], Rollout, np.ndarray]:
    """run(case), cached across the tests of this module."""
    return run(case)


def test_internal_defaults_hand_frame_no_filter() -> None:
    """Every shipped controller uses the hand-frame internal impedance without the low-pass."""
    for name in ("motion_internal", "all_loops", "motion_internal_gains_x10", "motion_internal_stiff"):
        cfg = load_controller_config(name)
        assert cfg.internal.frame == "hand" and cfg.internal.filter_hz == 0.0, name


def test_internal_frame_rejects_unknown() -> None:
    """internal.frame is one of hand / world / retune; anything else is rejected naming it."""
    from coop_envs.baselines.config import CascadeConfig

    with pytest.raises(ConfigError, match="frame"):
        from_dict(CascadeConfig, {"internal": {"frame": "tool"}}, "controller")


def test_free_motion_internal_stable_without_filter() -> None:
    """free_motion_internal, no filter: hand frame and online re-tuning stay small and free of the
    period-2 oscillation."""
    for frame in ("hand", "retune"):
        m, r, _ = _run(Case("free_motion_internal", internal=(("frame", frame), ("filter_hz", 0.0))))
        assert not m["terminated"], frame
        assert m["internal_force_peak"] < 0.02, (frame, m["internal_force_peak"])
        assert nyquist_amplitude(r.internal_wrench[SETTLED, 1]) < 1e-4, frame


def test_world_frozen_internal_impedance_oscillates_at_nyquist() -> None:
    """The thesis-literal world-frozen impedance without filter breaks into a period-2 (500 Hz at
    1 ms) oscillation; the 100 Hz filter masks it."""
    m, r, _ = _run(Case("free_motion_internal", internal=(("frame", "world"), ("filter_hz", 0.0))))
    fy = r.internal_wrench[:, 1]
    assert m["internal_force_peak"] > 1.0
    assert nyquist_amplitude(fy[SETTLED]) > 1.0
    assert dominant_frequency(fy[SETTLED], 1e-3) == pytest.approx(500.0, abs=5.0)
    m, _, _ = _run(Case("free_motion_internal", internal=(("frame", "world"), ("filter_hz", 100.0))))
    assert m["internal_force_peak"] < 0.02


def test_internal_impedance_eigen_band_every_scenario() -> None:
    """eig(Lambda_i(q) D_i^-1) stays in [0.6, 1.5] along every thesis scenario's motion for the
    hand-frame D_i; the world-frozen D_i leaves it (up to > 5) under the 0.2 rad rotation."""
    scene = load_scene()
    env = CoopImpedanceEnv()
    for name in THESIS_SCENARIOS:
        q = reference_demand(scene, load_scenario(name), dt=0.02).q
        lo, hi = eigen_band(q, "hand", env)
        assert 0.6 <= lo <= hi <= 1.5, (name, lo, hi)
        if name.startswith("free_motion"):
            assert eigen_band(q, "world", env)[1] > 5.0, name


def test_measured_force_form_limit_cycle() -> None:
    """Form "measured" (positive force feedback, gain S_env/S_o ~ 0.99) never settles: a ~11 Hz limit
    cycle that loses contact (0 N) every few cycles and overshoots 5 N by > 20%."""
    m, r, _ = _run(Case("wall_all_loops", "all_loops_measured", scenario_edit=_long(3.0)))
    f, t = r.contact_force[:, 2], r.time
    late = f[t > 1.0]
    assert np.isnan(m["contact_force_settling_time"])
    assert late.min() == 0.0 and late.max() > 6.0
    assert 5.0 < dominant_frequency(late, 1e-3) < 20.0


def test_corrected_form_settles_exactly() -> None:
    """Form "corrected" (model form + bounded integral of the measured error, negative feedback)
    settles and removes the model form's steady-state contact-force error."""
    mc, rc, _ = _run(Case("wall_all_loops", "all_loops", object=(("form", "corrected"),), scenario_edit=_long(3.0)))
    mm, _, _ = _run(Case("wall_all_loops", "all_loops", scenario_edit=_long(3.0)))
    assert not np.isnan(mc["contact_force_settling_time"])
    assert mc["contact_force_steady_state_error"] < 0.25 * mm["contact_force_steady_state_error"]
    assert rc.contact_force[rc.time > 1.0, 2].min() > 4.0  # never loses contact


# --- a consistent first step (item 2), same-instant quantities (item 6), episodes that differ (item 8) ---
@pytest.mark.parametrize(("fast", "kind"), [(False, "philips"), (True, "philips"), (False, "ideal"), (True, "ideal")])
def test_reset_is_static_equilibrium(fast: bool, kind: str) -> None:
    """The first observation is a held object: the sensors carry its weight (within the welds' 2%
    softness), with no internal wrench to speak of (was 0.32 N / 0.037 N m with unactuated arms)."""
    kw = {"arm_model": "ideal", "scenario": "report_translation"} if kind == "ideal" else {}
    env = CoopImpedanceEnv(fast=fast, **kw)
    _, info = env.reset(seed=0)
    h = env.physics.ee_wrenches()
    weight = env.scene.object.mass * 9.81
    assert h[:, 0].sum() == pytest.approx(weight, rel=0.02)
    assert np.abs(h[:, 1:3].sum(axis=0)).max() < 1e-3
    h_int = info["internal_wrench"].reshape(-1, 6)
    assert np.linalg.norm(h_int[:, :3], axis=1).max() < 5e-3
    assert np.linalg.norm(h_int[:, 3:], axis=1).max() < 2e-3


@pytest.mark.parametrize("fast", [False, True])
def test_reported_quantities_share_one_instant(fast: bool) -> None:
    """info pairs h_I with h_Id of the sensors' instant, and the rotation error uses the attitude of
    the same instant as the position error and the references (qpos, not the one-step-old xmat)."""
    from coop_envs.baselines import CascadePolicy

    from coop_envs.geometry import orientation_error, quat_to_matrix

    env = CoopImpedanceEnv(scenario="compression_2n", fast=fast)  # h_Id ramps over 0.2-0.7 s
    obs, _ = env.reset(seed=0)
    policy = CascadePolicy(load_controller_config("motion_internal"))
    for _ in range(300):
        h_d_before = env.references.h_int.copy()
        obs, _, _, _, info = env.step(policy.act(obs))
        np.testing.assert_array_equal(info["internal_wrench_desired"], h_d_before)
        ph, refs = env.physics, env.references
        expected = np.linalg.norm(orientation_error(quat_to_matrix(ph.object_quat()), refs.R))
        assert info["rotation_error"] == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert np.abs(h_d_before).max() > 0.1  # the ramp is under way, so the pairing mattered


def test_episode_seed_draws_initial_offset() -> None:
    """Every thesis scenario draws the random part of its initial offset from the reset seed."""
    for name in THESIS_SCENARIOS:
        env = CoopImpedanceEnv(scenario=name)
        a, b, c = (env.obs_layout.get(env.reset(seed=s)[0], "object_pos").copy() for s in (0, 1, 0))
        assert np.abs(a - b).max() > 1e-5 and np.array_equal(a, c), name


# --- physics (item 7) ------------------------------------------------------------------------------
def test_dynamic_wall_from_sphere_motion() -> None:
    """Welds off, g = 0: the sphere bounces off the wall; the force inferred from its own motion,
    -m dv/dt, is S d + B d_dot with S = 1e4 N/m and B = 1 N s/m and never pulls."""
    env = CoopImpedanceEnv(scenario="wall_motion_only", fast=False, scene_overrides={"gravity": (0.0, 0.0, 0.0)})
    env.reset(seed=0)
    ph, sc = env.physics, env.scene
    d = ph.data
    d.eq_active[:] = 0
    touch = sc.wall.position - sc.object.radius
    d.qpos[ph.object_qpos.start + 2] = touch - 1e-4
    d.qvel[ph.object_dof] = 0.0
    d.qvel[ph.object_dof.start + 2] = 0.05  # m/s towards the wall
    d.ctrl[:] = 0.0
    pen, vel, force = [], [], []
    for _ in range(200):
        z, v = float(ph.object_position()[2]), float(d.qvel[ph.object_dof.start + 2])
        assert not ph.step(np.zeros(6 * sc.n_arms))
        pen.append(z - touch)
        vel.append(v)
        force.append(-sc.object.mass * (d.qvel[ph.object_dof.start + 2] - v) / sc.timestep)
    pen, vel, force = np.array(pen), np.array(vel), np.array(force)
    assert vel[-1] < 0  # it came back
    assert force.min() > -1e-9  # never pulls
    np.testing.assert_allclose(force[pen <= 0], 0.0, atol=1e-9)
    inside = (pen > 0) & (1e4 * pen + vel > 0)
    (s, b), *_ = np.linalg.lstsq(np.c_[pen[inside], vel[inside]], force[inside], rcond=None)
    assert s == pytest.approx(1e4, rel=1e-6) and b == pytest.approx(1.0, rel=1e-4)


def test_newton_euler_on_sensor_wrenches() -> None:
    """The object's Newton-Euler balance closes on the F/T sensor wrenches to 1e-6 N and 1e-6 N m
    along a cascade run with motion, rotation and wall contact."""
    from coop_envs.baselines import CascadePolicy

    env = CoopImpedanceEnv(scenario="wall_all_loops", fast=False)
    obs, _ = env.reset(seed=0)
    ph = env.physics
    m, d = ph.model, ph.data
    mass = m.body_mass[ph.object_body]
    inertia = m.body_inertia[ph.object_body]
    policy = CascadePolicy(load_controller_config("all_loops"))
    worst = np.zeros(2)
    for _ in range(700):
        v0 = d.qvel[ph.object_dof].copy()
        obs, *_ = env.step(policy.act(obs))
        h_new = ph.ee_wrenches()  # sensors at the step's start instant (t_k)
        r = ph.grasp_points() - ph.object_position_at_sensors()
        rot = d.xmat[ph.object_body].reshape(3, 3)
        acc = (d.qvel[ph.object_dof] - v0) / env.dt
        xfrc = d.xfrc_applied[ph.object_body]
        f = h_new[:, :3].sum(axis=0) + mass * m.opt.gravity + xfrc[:3]
        mu = (h_new[:, 3:] + np.cross(r, h_new[:, :3])).sum(axis=0) + xfrc[3:]
        w = v0[3:]
        euler = inertia * acc[3:] + np.cross(w, inertia * w)  # body frame
        worst = np.maximum(worst, [np.abs(mass * acc[:3] - f).max(), np.abs(euler - rot.T @ mu).max()])
    assert worst[0] < 1e-6 and worst[1] < 1e-6, worst


def test_weld_solref_at_least_two_steps() -> None:
    """The welds' time constant is >= 2 dt (MuJoCo clamps it silently otherwise), and smaller is rejected."""
    env = CoopImpedanceEnv()
    m = env.physics.model
    assert np.all(m.eq_solref[:, 0] >= 2 * m.opt.timestep)
    with pytest.raises(ConfigError, match="solref"):
        CoopImpedanceEnv(scene_overrides={"timestep": 0.002})


def test_weld_rotational_margin() -> None:
    """At the termination bound on the internal moment the welds twist by less than their 1 mrad bound
    (an internal torsion held by the arms' J^T; compliance about 6.4e-4 rad/(N m) at 0.5 N m)."""
    from coop_envs.arm_model import ArmModel

    env = CoopImpedanceEnv(scenario="free_motion_motion_only", fast=False)
    env.reset(seed=0)
    ph, sc = env.physics, env.scene
    arms = [ArmModel(sc.arm, np.array(b), np.array(sc.gravity)) for b in sc.base_positions]
    mu = env.limits.max_internal_moment
    extra = np.array([[0, 0, 0, 0, mu, 0], [0, 0, 0, 0, -mu, 0]], dtype=float)  # torsion about the grasp axis
    h0 = ph.ee_wrenches().copy()
    for _ in range(300):
        q = ph.arm_q()
        ph.step(np.concatenate([a.gravity(q[i]) + a.jacobian(q[i]).T @ (h0[i] + extra[i]) for i, a in enumerate(arms)]))
    assert np.linalg.norm(env.true_internal_wrench()[3:6]) == pytest.approx(mu, rel=1e-3)
    assert ph.grasp_drift()[:, 1].max() < 1e-3


# --- mechanisms (items 3-5) ------------------------------------------------------------------------
def test_motion_only_internal_force_bounded_as_dt_changes() -> None:
    """Motion only: the internal force's peak depends on dt (about dt^-0.67 at a fixed weld, docs/scenarios.md;
    the 2 ms row here also softens the weld), but it stays bounded (< 3 N, no growth over the last 0.5 s) at
    dt = 0.5, 1 and 2 ms."""
    for dt, solref in ((0.0005, None), (0.001, None), (0.002, 0.004)):
        m, r, _ = _run(Case("free_motion_motion_only", dt=dt, weld_solref=solref))
        f = np.linalg.norm(r.internal_wrench.reshape(len(r.time), -1, 6)[:, 0, :3], axis=1)
        assert not m["terminated"] and m["internal_force_peak"] < 3.0, (dt, m["internal_force_peak"])
        late = f[r.time > r.time[-1] - 0.5]
        assert late.max() <= 1.05 * late[0] + 1e-3, dt  # not growing once the motion is over


def test_c2_contact_ramp_makes_the_object_impedance_consistent() -> None:
    """With a C^2 (min-jerk, 50 ms) contact ramp x_od follows x_oc (lag < 0.05 mm, against 0.38 mm for
    the linear ramp's velocity kinks), so motion + object equals motion only, without the torque peak."""
    ramp = contact_ramp("min_jerk", 0.05)
    lag_c2 = desired_object_lag(Case("wall_all_loops", "motion_object", scenario_edit=ramp))
    lag_lin = desired_object_lag(Case("wall_all_loops", "motion_object"))
    assert lag_c2 < 5e-5 < 3e-4 < lag_lin
    mo, _, _ = _run(Case("wall_all_loops", "motion_object", scenario_edit=ramp))
    mm, _, _ = _run(Case("wall_all_loops", "motion_only", scenario_edit=ramp))
    assert mo["contact_force_steady_state_error"] == pytest.approx(mm["contact_force_steady_state_error"], rel=0.05)
    assert mo["peak_torque"] < 4.0


# --- issue 25: a reset at rest, the eigenvalue band of every step, the lag of one instant --------------
@pytest.mark.parametrize("kind", ["philips", "ideal"])
def test_reset_is_at_rest(kind: str) -> None:
    """The reset state is a rest state of the soft welds: nothing accelerates at t = 0 (< 1e-6 m/s^2,
    rad/s^2), and the held object stays put over the first steps under the holding commands.
    ``rest_reset=False`` keeps the v0 reset, whose unstrained welds accelerate the object (0.17 m/s^2)."""
    kw = {"arm_model": "ideal", "scenario": "report_translation"} if kind == "ideal" else {}
    for rest in (True, False):
        env = CoopImpedanceEnv(rest_reset=rest, **kw)
        env.reset(seed=0)
        ph = env.physics
        acc = float(np.abs(ph.data.qacc).max())
        if rest:
            assert acc < 1e-6, acc
            p0 = ph.object_position().copy()
            hold = ph.data.ctrl.copy() if kind == "philips" else ph.data.xfrc_applied[ph.ee_bodies].ravel().copy()
            for _ in range(20):
                ph.step(hold)
            assert np.abs(ph.object_position() - p0).max() < 1e-9
        else:
            assert np.abs(ph.data.qacc[ph.object_dof]).max() > 0.05


def test_eigen_band_is_recorded_at_every_step() -> None:
    """run(record_q=True) records q at every control step (the fused rollout would call act once), so the
    band along free_motion_internal is real: hand frame 0.70-1.40, world-frozen 0.11-8.9 (not 1-1)."""
    m, _, q = run(Case("free_motion_internal"), record_q=True)
    assert q.shape == (m["steps"], 2, 6)
    env = CoopImpedanceEnv()
    lo, hi = eigen_band(q, "hand", env)
    assert 0.6 < lo < 0.8 and 1.3 < hi < 1.5, (lo, hi)
    lo, hi = eigen_band(q, "world", env)
    assert lo < 0.2 and hi > 5.0, (lo, hi)


def test_case_model_overrides_plant_and_controller_alike() -> None:
    """Case.model replaces a scene field in the plant (MuJoCo) and in the controller's model together;
    Case.motion a motion-loop field."""
    env, cfg = build(Case("free_motion_motion_only", motion=(("kv", (6.0,) * 6),),
                          model=(("gravity", (0.0, 0.0, -1.0)),)))
    assert tuple(env.physics.model.opt.gravity) == (0.0, 0.0, -1.0) == cfg.gravity
    assert cfg.motion.kv == (6.0,) * 6
    default_env, default_cfg = build(Case("free_motion_motion_only"))
    assert default_cfg.gravity == tuple(default_env.physics.model.opt.gravity) == (-9.81, 0.0, 0.0)


def test_motion_only_internal_wrench_is_the_welds_stretch_and_twist() -> None:
    """Fig. 4.5 (docs/scenarios.md): the motion-only internal force lies along the grasp axis (EE 2 -> EE 1)
    and is the welds' spring force of the stick's length change, f_I ≈ k_f ΔL u; the internal moment is
    their spring moment of the EEs' relative rotation, μ_I ≈ K δ (measured R² 0.986 and 0.980)."""
    from coop_envs.baselines.isolation import _offset, _r2, _weld_series

    s = _weld_series(Case("free_motion_motion_only", scenario_edit=_offset()))
    f, u = s["wrench"][:, :3], s["axis"]
    k = int(np.argmax(np.linalg.norm(f, axis=1)))
    assert abs(f[k] @ u[k]) / np.linalg.norm(f[k]) > 0.99
    r2f, kf = _r2(f.ravel()[:, None], (s["stretch"][:, None] * u).ravel()[:, None])
    assert r2f > 0.95 and kf[0, 0] > 0  # a stretched stick pulls: tension along +u on arm 1
    assert _r2(s["wrench"][:, 3:], s["twist"])[0] > 0.95
