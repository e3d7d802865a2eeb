"""The cascade controller: reproduction of the thesis's scenarios and the controller's identities."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest
from coop_envs.baselines import CascadePolicy, load_controller_config
from coop_envs.baselines.cascade import CascadeController
from coop_envs.baselines.config import CascadeConfig
from coop_envs.baselines.evaluate import metrics, rollout

from coop_envs.config import from_dict
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.geometry import grasp_matrix
from coop_envs.scenarios import ScenarioReference, load_scenario


@functools.cache
def run(scenario: str, controller: str | None = None) -> dict[str, float]:
    """Metrics of one seeded episode of the cascade (cached: scenarios are shared by tests)."""
    env = CoopImpedanceEnv(scenario=scenario)
    name = controller or env.scenario.controller
    r = rollout(env, CascadePolicy(load_controller_config(name)), 0)
    c = env.scenario.contact
    return metrics(r, c.ramp.start if c else None)


def test_free_motion_pose_errors_converge() -> None:
    """Free motion: every loop configuration drives the object pose error to zero, grasp intact."""
    for sc in ("free_motion_motion_only", "free_motion_internal", "free_motion_gains_x10", "free_motion_stiff"):
        m = run(sc)
        assert m["position_error_final"] < 2e-4 and m["rotation_error_final"] < 2e-3, (sc, m)
        assert not m["terminated"] and m["grasp_drift_ok"]


def test_internal_impedance_reduces_internal_wrench() -> None:
    """Internal wrench: motion-only > with internal impedance, which converges to zero."""
    mo, mi = run("free_motion_motion_only"), run("free_motion_internal")
    assert mo["internal_force_peak"] > 10 * mi["internal_force_peak"]
    assert mo["internal_moment_peak"] > mi["internal_moment_peak"]
    assert mi["internal_force_rms_settled"] < 0.01 and mo["internal_force_rms_settled"] > 0.1


def test_gain_variants_raise_internal_wrench() -> None:
    """Gains x10 (fig. 4.7) and S_i0 = 2000 (fig. 4.8) give larger internal forces than nominal (4.6)."""
    nominal = run("free_motion_internal")["internal_force_peak"]
    assert run("free_motion_gains_x10")["internal_force_peak"] > 2 * nominal
    assert run("free_motion_stiff")["internal_force_peak"] > 2 * nominal


def test_compression_converges_to_2n() -> None:
    """Fig. 4.9: the desired 2 N squeeze is reached: internal force error vanishes."""
    m = run("compression_2n")
    assert m["internal_force_error_final"] < 0.01
    assert abs(m["internal_force_rms_settled"] - 2.0) < 0.01


def test_tension_converges() -> None:
    """The sign test of controllers.md §2: a desired tension (negative squeeze) is reached too."""
    src = load_scenario("compression_2n")
    cfg = dataclasses.replace(src, internal_wrench=dataclasses.replace(src.internal_wrench, squeeze=-2.0))
    env = CoopImpedanceEnv(scenario="compression_2n")
    env._set_scenario(cfg)
    r = rollout(env, CascadePolicy(load_controller_config("motion_internal")), 0)
    f1 = r.internal_wrench[-1, :3]
    assert f1[1] == pytest.approx(2.0, abs=0.01)  # arm 1 (+y side) pulls the object towards +y


def test_disturbance_rejected() -> None:
    """Fig. 4.10: pose errors converge and the internal wrench stays near zero under the sines."""
    m = run("disturbance")
    assert m["position_error_final"] < 5e-4
    assert m["internal_force_rms_settled"] < 0.05


def test_wall_all_loops_reaches_5n_better_than_motion_only() -> None:
    """Figs. 5.3/5.4: all loops reach 5 N with less overshoot and shorter settling than motion-only."""
    mo, al = run("wall_motion_only"), run("wall_all_loops")
    assert al["contact_force_steady_state_error"] < 0.05
    assert al["contact_force_overshoot_pct"] < mo["contact_force_overshoot_pct"]
    settle_mo = mo["contact_force_settling_time"]
    assert np.isnan(settle_mo) or al["contact_force_settling_time"] < settle_mo
    assert al["internal_force_rms_settled"] < 0.01 < mo["internal_force_rms_settled"]


def test_underdamped_object_impedance_converges() -> None:
    """Fig. D.3: underdamped object impedance: contact force and internal wrench still converge."""
    m = run("wall_underdamped")
    assert m["contact_force_steady_state_error"] < 0.05 and m["internal_force_rms_settled"] < 0.01


def test_motion_loop_error_dynamics() -> None:
    """Motion-only free start: the object error follows x'' + K_v x' + K_p x = 0 (T3.23)."""
    env = CoopImpedanceEnv(scenario="free_motion_motion_only")
    r = rollout(env, CascadePolicy(load_controller_config("motion_only")), 0)
    t = r.time
    sel = t < 0.1  # before the commanded motion starts: pure decay of the 5 mm initial offset
    # Analytic solution with x(0) = -5 mm (error = commanded - actual), x'(0) = 0: zeta = 0.6, wn = 10 rad/s.
    wn, z = 10.0, 0.6
    wd = wn * np.sqrt(1 - z**2)
    x = -0.005 * np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))
    assert np.max(np.abs(r.object_position_error[sel, 0] - x[sel])) < 1.5e-4


def test_internal_wrench_in_null_space_and_opposite() -> None:
    """T3.43: the controller's internal wrench lies in Ker(G); for two arms f_I2 = -f_I1."""
    env = CoopImpedanceEnv(scenario="free_motion_motion_only")
    pol = CascadePolicy(load_controller_config("motion_only"))
    obs, _ = env.reset(seed=0)
    for _ in range(200):
        obs, *_ = env.step(pol.act(obs))
    ph = env.physics
    g = grasp_matrix(ph.grasp_points() - ph.object_position())
    h = env.true_internal_wrench()
    assert np.abs(h).max() > 1e-3  # motion-only: a real internal wrench has built up
    assert np.abs(g @ h).max() < 1e-9
    assert np.allclose(h[6:9], -h[0:3], atol=1e-9)


def test_tuning_identities() -> None:
    """T4.14-T4.17 in the kernel: D = scale Lambda(q0) (Pinocchio's), eig(D^-1 S) = S_i0, B = 2 Q B_0 S_0^(1/2) Q^T."""
    env = CoopImpedanceEnv(scenario="free_motion_internal")
    obs, _ = env.reset(seed=0)
    s0 = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0)
    base = load_controller_config("motion_internal")
    cfg = dataclasses.replace(base, internal=dataclasses.replace(base.internal, s0=s0, scale=3.0))
    ctrl = CascadeController(cfg, 2)
    ctrl.compute(obs)
    q0 = env.obs_layout.get(obs, "q").astype(float).reshape(2, 6)
    for i, arm in enumerate(ctrl.arms):
        lam = arm.ee_inertia(q0[i])
        d = np.linalg.inv(ctrl.views["dinv"][i])
        np.testing.assert_allclose(d, 3.0 * lam, rtol=1e-9, atol=1e-12)
        eig = np.sort(np.linalg.eigvals(ctrl.views["dinv"][i] @ ctrl.views["simp"][i]).real)
        np.testing.assert_allclose(eig, np.sort(s0), rtol=1e-9)
        q = np.linalg.cholesky(lam)
        np.testing.assert_allclose(ctrl.views["bimp"][i], 3.0 * 2.0 * q @ np.diag(np.sqrt(s0)) @ q.T, rtol=1e-9,
                                   atol=1e-12)


def test_predict_batch_equals_act() -> None:
    """predict on a batch of observations equals act on each observation."""
    envs = [CoopImpedanceEnv(scenario=s) for s in ("wall_all_loops", "free_motion_internal")]
    obs = np.stack([e.reset(seed=k)[0] for k, e in enumerate(envs)])
    cfg = load_controller_config("all_loops")
    batch, _ = CascadePolicy(cfg).predict(obs, episode_start=np.array([True, True]))
    for k in range(2):
        single = CascadePolicy(cfg).act(obs[k])
        assert np.allclose(batch[k], np.clip(single, -1, 1), atol=1e-6)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"motion": {"kp": [100, 100, 100, 100, -1, 100]}}, "motion.kp"),
        ({"object": {"stiffness_net": [98.7, 98.7, 0.0, 98.7, 98.7, 98.7]}}, "object.stiffness_net"),
        ({"internal": {"b0": [1, 1, 1, 1, 1, 0]}}, "internal.b0"),
        ({"gains": {}}, "gains"),
    ],
)
def test_bad_controller_config_rejected(data: dict, field: str) -> None:
    """A non-positive-definite gain, a non-PD S_o - S_env or an unknown key is rejected, naming it."""
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        from_dict(CascadeConfig, data)


def test_near_singular_jacobian_no_nan() -> None:
    """A near-singular arm (wrist pitch at 90 deg) gets finite torques from the damped inverse."""
    env = CoopImpedanceEnv(scenario="free_motion_motion_only")
    obs, _ = env.reset(seed=0)
    ctrl = CascadeController(load_controller_config("motion_only"), 2)
    ctrl.compute(obs)
    o = obs.copy()
    q = env.obs_layout.slices["q"]
    o[q.start + 4] = np.pi / 2  # arm 1 wrist pitch: J4 and J6 align
    tau = ctrl.compute(o)
    assert np.isfinite(tau).all() and ctrl.singular_steps == 1


def test_cli_evaluate_writes_files(tmp_path) -> None:
    """coop-envs evaluate writes metrics.json with the documented keys, the series and the figure."""
    from coop_envs.cli import main

    assert main(["evaluate", "--scenario", "free_motion_internal", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("internal_force_peak", "internal_moment_rms", "position_error_final", "contact_force_overshoot_pct",
                "contact_force_settling_time", "contact_force_steady_state_error", "peak_torque", "grasp_drift_ok"):
        assert key in doc["metrics"]
    assert (tmp_path / "timeseries.npz").stat().st_size > 0 and (tmp_path / "figure.png").stat().st_size > 0


@pytest.mark.parametrize("n_arms", [3, 4])
def test_cascade_generalises_to_n_philips_arms(n_arms: int) -> None:
    """N Philips arms around the sphere: the cascade reaches the 2 N squeeze and the commanded pose."""
    env = CoopImpedanceEnv(n_arms=n_arms, scenario="compression_2n")
    cfg = dataclasses.replace(load_controller_config("motion_internal"), base_positions=env.scene.base_positions)
    m = metrics(rollout(env, CascadePolicy(cfg, n_arms), 0), None)
    assert m["internal_force_error_final"] < 0.01 and m["position_error_final"] < 2e-4
    assert not m["terminated"] and m["grasp_drift_ok"]


def test_kernel_geometry_matches_reference() -> None:
    """The compiled kernel's e, L, L_dot and Rodrigues equal their sum-of-columns definitions (T3.13,
    T3.16) and finite differences."""
    from coop_envs.baselines import kernel

    from coop_envs import geometry as geo

    def skew(x: np.ndarray) -> np.ndarray:
        return np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])

    def e_def(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
        return 0.5 * sum(np.cross(ra[:, k], rb[:, k]) for k in range(3))

    def l_def(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
        return -0.5 * sum(skew(rb[:, k]) @ skew(ra[:, k]) for k in range(3))

    def t(m: np.ndarray) -> tuple:
        return tuple(np.asarray(m, dtype=float).ravel())

    def arr(x: tuple) -> np.ndarray:
        return np.array(x).reshape(3, 3) if len(x) == 9 else np.array(x)

    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(20):
        ra, rb = geo.rotvec_to_matrix(rng.normal(size=3)), geo.rotvec_to_matrix(rng.normal(size=3))
        wa, wb, rv = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(arr(kernel.orientation_error3(t(ra), t(rb))), e_def(ra, rb), atol=1e-14)
        np.testing.assert_allclose(geo.orientation_error(ra, rb), e_def(ra, rb), atol=1e-14)
        np.testing.assert_allclose(arr(kernel.error_jacobian3(t(ra), t(rb))), l_def(ra, rb), atol=1e-14)
        np.testing.assert_allclose(arr(kernel.rodrigues3(t(rv))), geo.rotvec_to_matrix(rv), atol=1e-14)
        np.testing.assert_allclose(geo.matrix_to_rotvec(arr(kernel.rodrigues3(t(rv * 0.3)))), rv * 0.3, atol=1e-12)
        m3 = rng.normal(size=(3, 3)) + 3 * np.eye(3)
        np.testing.assert_allclose(arr(kernel.solve3(t(m3), t(wa))), np.linalg.solve(m3, wa), rtol=1e-12)
        ra_p, rb_p = geo.rotvec_to_matrix(eps * wa) @ ra, geo.rotvec_to_matrix(eps * wb) @ rb
        ra_m, rb_m = geo.rotvec_to_matrix(-eps * wa) @ ra, geo.rotvec_to_matrix(-eps * wb) @ rb
        l_dot = (l_def(ra_p, rb_p) - l_def(ra_m, rb_m)) / (2 * eps)
        np.testing.assert_allclose(arr(kernel.error_jacobian_dot3(t(ra), t(rb), t(wa), t(wb))), l_dot, atol=1e-8)
        e_dot = (e_def(ra_p, rb_p) - e_def(ra_m, rb_m)) / (2 * eps)  # d/dt e = L^T w_b - L w_a
        lm = arr(kernel.error_jacobian3(t(ra), t(rb)))
        np.testing.assert_allclose(e_dot, lm.T @ wb - lm @ wa, atol=1e-8)


# --- The compiled controller_step: reference cross-check, bit-identity, modulation, options. ---


@functools.cache
def recorded(scenario: str, steps: int = 700) -> np.ndarray:
    """Observations (float32) of one episode of the default cascade (recorded once, shared)."""
    env = CoopImpedanceEnv(scenario=scenario)
    pol = CascadePolicy(load_controller_config(env.scenario.controller))
    obs, _ = env.reset(seed=0)
    out = [obs]
    for _ in range(steps - 1):
        obs, *_ = env.step(pol.act(obs))
        out.append(obs)
    return np.array(out)


def _variant(name: str, **internal: object) -> CascadeConfig:
    cfg = load_controller_config(name)
    return dataclasses.replace(cfg, internal=dataclasses.replace(cfg.internal, **internal))


@pytest.mark.parametrize(("scenario", "controller"), [("wall_all_loops", "all_loops"),
                                                      ("free_motion_internal", "motion_internal"),
                                                      ("wall_motion_object", "motion_object_measured")])
def test_kernel_matches_reference_kernel_and_pinocchio(scenario: str, controller: str) -> None:
    """On recorded observations the compiled step equals the numpy kernel + Pinocchio controller it
    replaced to 1e-12 N m (world-frozen gains with the 100 Hz filter: the equations both define)."""
    import cascade_reference

    cfg = _variant(controller, frame="world", filter_hz=100.0)
    new, ref = CascadeController(cfg, 2), cascade_reference.CascadeController(cfg, 2)
    worst = 0.0
    for o in recorded(scenario):
        worst = max(worst, float(np.abs(new.compute(o) - ref.compute(o)).max()))
    assert worst < 1e-12


def test_compiled_loop_bit_identical_to_compute() -> None:
    """controller_step called from a compiled loop gives exactly compute()'s torques, float32 or float64 obs."""
    from numba import njit

    @njit
    def run_all(fn, obs, state, params, mod, tau, out):
        for k in range(obs.shape[0]):
            fn(obs[k], state, params, mod, tau)
            out[k] = tau

    obs = recorded("wall_all_loops")
    cfg = load_controller_config("all_loops")
    py = CascadeController(cfg, 2)
    ref = np.array([py.compute(o).copy() for o in obs])
    fn, state, params, mod, tau = CascadeController(cfg, 2).kernel_args()
    out = np.zeros_like(ref)
    run_all(fn, obs, state, params, mod, tau, out)
    assert np.array_equal(out, ref)
    c64 = CascadeController(cfg, 2)
    assert np.array_equal(np.array([c64.compute(o.astype(np.float64)).copy() for o in obs]), ref)
    py.reset()  # reset re-arms the same buffers: the episode repeats exactly
    assert np.array_equal(np.array([py.compute(o).copy() for o in obs[:50]]), ref[:50])


def test_modulation_semantics() -> None:
    """Neutral modulation changes nothing; d_pose equals a shifted command; tau_res is added; the S_i
    factor equals S_i0 x f with B_i0 / sqrt(f); the S_o, B_o factors equal the scaled totals."""
    obs = recorded("wall_all_loops").astype(np.float64)
    lay = CoopImpedanceEnv().obs_layout.slices
    cfg = load_controller_config("all_loops")

    def run(c: CascadeController, o_seq: np.ndarray) -> np.ndarray:
        return np.array([c.compute(o).copy() for o in o_seq])

    base = run(CascadeController(cfg, 2), obs)
    c = CascadeController(cfg, 2)
    c.set_modulation(np.zeros(6), np.zeros(12), np.ones(4), np.zeros(12))
    assert np.array_equal(run(c, obs), base)
    dp = np.array([1e-3, -5e-4, 2e-4, 0.0, 0.0, 0.0])
    shifted = obs.copy()
    shifted[:, lay["ref_pos"]] += dp[:3]
    c = CascadeController(cfg, 2)
    c.set_modulation(d_pose=dp)
    assert np.array_equal(run(c, obs), run(CascadeController(cfg, 2), shifted))
    tr = np.linspace(-0.1, 0.1, 12)
    c = CascadeController(cfg, 2)
    c.set_modulation(tau_res=tr)
    np.testing.assert_allclose(run(c, obs) - base, np.tile(tr, (len(obs), 1)), atol=1e-12)
    f = 2.0
    c = CascadeController(cfg, 2)
    c.set_modulation(gain_factors=np.array([1.0, 1.5, 0.8, f]))
    ic, oc = cfg.internal, cfg.object
    sel = np.asarray(cfg.environment.contact_directions)
    equiv = dataclasses.replace(
        cfg,
        internal=dataclasses.replace(ic, s0=tuple(f * np.asarray(ic.s0)), b0=tuple(np.asarray(ic.b0) / np.sqrt(f))),
        object=dataclasses.replace(oc, stiffness_net=tuple(1.5 * cfg.s_o() - sel * cfg.environment.stiffness),
                                   damping_net=tuple(0.8 * cfg.b_o() - sel * cfg.environment.damping)),
    )
    np.testing.assert_allclose(run(c, obs), run(CascadeController(equiv, 2), obs), atol=1e-9)
    with pytest.raises(ConfigError, match="modulation"):
        c.set_modulation(d_pose=np.zeros(5))


def test_friction_compensation_model_and_modulation() -> None:
    """The friction modulation (b, c) adds b qd + c tanh(qd / eps) to every joint torque (to 1e-12 N m
    on recorded observations) and equals the same (b, c) as the controller's own arm model bit for bit."""
    obs = recorded("wall_all_loops").astype(np.float64)
    qd = obs[:, CoopImpedanceEnv().obs_layout.slices["qd"]]
    cfg = load_controller_config("all_loops")
    b, c, eps = 0.04, 0.003, cfg.friction_velocity_scale

    def run(ctrl: CascadeController) -> np.ndarray:
        return np.array([ctrl.compute(o).copy() for o in obs])

    base = run(CascadeController(cfg, 2))
    mod = CascadeController(cfg, 2)
    mod.set_modulation(friction=np.array([b, c]))
    modulated = run(mod)
    np.testing.assert_allclose(modulated - base, b * qd + c * np.tanh(qd / eps), rtol=0.0, atol=1e-12)
    model = dataclasses.replace(cfg, arm=dataclasses.replace(cfg.arm, joint_damping=b, joint_frictionloss=c))
    assert np.array_equal(run(CascadeController(model, 2)), modulated)


def _wall_force_error(controller: CascadeConfig, wall_stiffness: float) -> tuple[float, CascadeController]:
    """|mean contact force - 5 N| over the last 0.3 s of wall_all_loops on a wall of the given stiffness."""
    env = CoopImpedanceEnv(scenario="wall_all_loops", scene_overrides={"wall": {"stiffness": wall_stiffness}})
    # The commanded penetration is planned with the controller's wall model (as in the mismatch suite).
    env.reference = ScenarioReference(env.scenario, env.scene.grasp_points_object(), controller.environment.stiffness)
    pol = CascadePolicy(controller)
    r = rollout(env, pol, 0)
    assert not r.terminated
    return abs(float(np.mean(r.contact_force[r.time > 1.2, 2])) - 5.0), pol.controller


def test_corrected_form_and_cascade_pi_remove_stiff_wall_force_error() -> None:
    """Plant wall 2x stiffer than the controller's model: the model form misses 5 N by > 2 N; the
    bounded integral correction ("corrected") and the cascade_pi z set-point adaptation reach it within 0.5 N."""
    cfg = load_controller_config("all_loops")
    err_model, _ = _wall_force_error(cfg, 2.0e4)
    corrected = dataclasses.replace(cfg, object=dataclasses.replace(cfg.object, form="corrected", correction_gain=0.05,
                                                                   correction_bound=0.05))
    err_corr, ctrl = _wall_force_error(corrected, 2.0e4)
    pi = dataclasses.replace(cfg, adaptation=dataclasses.replace(cfg.adaptation, ki_force=5e-4, ki_internal=2.0))
    err_pi, ctrl_pi = _wall_force_error(pi, 2.0e4)
    assert err_model > 2.0 and err_corr < 0.5 and err_pi < 0.5, (err_model, err_corr, err_pi)
    assert -0.05 < ctrl.views["sc"][0] < 0.0  # c < 0 (force excess): x_od pulled off the stiff wall, within the bound
    # cascade_pi's internal-wrench offset stays in Ker G.
    g = grasp_matrix(ctrl_pi.views["p"])  # Ker G does not depend on the reference point once sum f = 0
    assert np.abs(g @ ctrl_pi.views["hoff"].ravel()).max() < 1e-9


def test_cascade_pi_offsets_do_not_leak_across_reset() -> None:
    """After a cascade_pi episode on a stiff wall (offsets far from zero), reset() makes the controller's
    torques on a new episode's first observations bit-identical to a fresh controller's."""
    pi = load_controller_config("cascade_pi")
    _, used = _wall_force_error(pi, 2.0e4)
    assert abs(used.views["sc"][1]) > 1e-4 and np.abs(used.views["hoff"]).max() > 0.0
    used.reset()
    fresh = CascadeController(pi, 2)
    env = CoopImpedanceEnv(scenario="wall_all_loops")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        tau = used.compute(obs.astype(float))
        assert np.array_equal(tau, fresh.compute(obs.astype(float)))
        obs, *_ = env.step(tau / env.action_scale)


@pytest.mark.parametrize("frame", ["hand", "retune", "world"])
def test_internal_frames_free_motion_without_filter(frame: str) -> None:
    """free_motion_internal without the filter: hand-frame and re-tuned gains keep the internal force
    small and the object on track; the thesis-literal world-frozen gains do not (period-2 oscillation)."""
    env = CoopImpedanceEnv(scenario="free_motion_internal")
    r = rollout(env, CascadePolicy(_variant("motion_internal", frame=frame, filter_hz=0.0)), 0)
    m = metrics(r, None)
    if frame == "world":
        assert r.terminated or m["internal_force_peak"] > 0.1
    else:
        assert not r.terminated and m["internal_force_peak"] < 0.05 and m["position_error_final"] < 2e-4, m


def test_seven_dof_chain_path() -> None:
    """7-DOF Panda models in the kernel: at rest on the desired trajectory with a commanded object
    acceleration a, the motion loop gives J qdd = [a; 0] and tau = RNEA(q, 0, qdd) + J^T h (Pinocchio)."""
    import pinocchio as pin
    from test_chain import _panda

    from coop_envs.env import ObservationLayout

    model = _panda()
    n, nj = 2, 7
    parts = [("q", n * nj), ("qd", n * nj), ("wrench", 6 * n), ("object_pos", 3), ("object_quat", 4),
             ("object_vel", 3), ("object_angvel", 3), ("contact_force", 3), ("ref_pos", 3), ("ref_rot", 9),
             ("ref_vel", 3), ("ref_angvel", 3), ("ref_acc", 3), ("ref_angacc", 3), ("ref_internal_wrench", 6 * n),
             ("ref_contact_force", 3), ("time", 1)]
    sl, start = {}, 0
    for name, size in parts:
        sl[name], start = slice(start, start + size), start + size
    layout = ObservationLayout(sl, start)
    cfg = load_controller_config("motion_internal")
    ctrl = CascadeController(cfg, n, models=[model, model], frame="panda_hand_tcp", layout=layout)
    rng = np.random.default_rng(4)
    obs = np.zeros(layout.size)
    q = rng.uniform(-1, 1, (n, nj))
    obs[sl["q"]] = q.ravel()
    obs[sl["object_pos"]], obs[sl["object_quat"]] = [0.3, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0]
    obs[sl["ref_pos"]], obs[sl["ref_rot"]] = [0.3, 0.0, 0.5], np.eye(3).ravel()
    acc = np.array([0.3, -0.2, 0.5])
    obs[sl["ref_acc"]] = acc
    tau = ctrl.compute(obs).reshape(n, nj)
    data = model.createData()
    for i in range(n):
        jac, qdd = ctrl.jacobians[i], ctrl.views["qdd"][i]
        np.testing.assert_allclose(jac @ qdd, np.r_[acc, 0.0, 0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(tau[i], pin.rnea(model, data, q[i], np.zeros(nj), qdd), atol=1e-9)
