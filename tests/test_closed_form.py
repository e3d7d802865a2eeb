"""Closed-form tests of the impedance loops (issue 25, item 8).

Each loop is a linear second-order system whose continuous solution is known in closed form; the
simulation or the controller integrates it with **semi-implicit (symplectic) Euler**
(v_k+1 = v_k + dt a_k, x_k+1 = x_k + dt v_k+1): MuJoCo's ``implicitfast`` step of a plant without
joint damping, and the cascade's ``_integrate`` of x_od and x_ir. Two kinds of check follow from that:

- the exact discrete law (the same recurrence written out here in float64): agreement to round-off;
- the continuous closed form: semi-implicit Euler is first-order accurate, so the error is
  e(dt) = C dt + O(dt^2). The tests assert that order directly, e(dt) / e(dt/2) in [1.8, 2.2]
  (2 up to the O(dt^2) term), and bound e at the default 1 ms by the first-order estimate
  C dt with C measured from the dt/2 run (a factor 1.1 for the O(dt^2) remainder).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from coop_envs.baselines.cascade import CascadeController
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import rollout
from coop_envs.baselines.ideal import IdealImpedancePolicy, load_ideal_config
from coop_envs.baselines.kernel import SLOT_OD, slot_id

from coop_envs.env import CoopImpedanceEnv
from coop_envs.geometry import orientation_error
from coop_envs.scenarios import InitialOffsetConfig, load_scenario

OFFSET = 2e-3  # [m] initial object offset along y (no gravity component, no moment about the centre)


def _second_order(mass: float, damping: float, stiffness: float, x0: np.ndarray, t: np.ndarray,
                  force: np.ndarray | None = None) -> np.ndarray:
    """Closed form x(t) of M x'' + B x' + S x = f (matrices or scalars, constant f), x(0) = x0,
    x'(0) = 0: the state [x; x'] = expm(A t) s0 + (expm(A t) - I) A^-1 [0; M^-1 f]."""
    m, b, s = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (mass, damping, stiffness))
    n = m.shape[0]
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ s, -minv @ b]])
    s0 = np.concatenate([np.atleast_1d(x0), np.zeros(n)])
    u = np.concatenate([np.zeros(n), minv @ (np.zeros(n) if force is None else force)])
    ainv_u = np.linalg.solve(a, u)
    return np.array([(e @ s0 + (e - np.eye(2 * n)) @ ainv_u)[:n] for e in (scipy.linalg.expm(a * tk) for tk in t)])


def _assert_first_order(errors: dict[float, float]) -> None:
    """errors {dt: max error}: halving dt halves the error (first order), and the 1 ms error is within
    the first-order estimate from the finer run."""
    (dt1, e1), (dt2, e2) = sorted(errors.items(), reverse=True)
    assert dt1 == pytest.approx(2 * dt2)
    assert 1.8 <= e1 / e2 <= 2.2, errors
    assert e1 <= 1.1 * (e2 / dt2) * dt1, errors


# --- the ideal manipulators' object impedance: a physical closed loop --------------------------------
def _ideal_offset_response(dt: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Object position error along y (actual - commanded) of two ideal arms holding the sphere still
    from a 2 mm offset along y, the time (s) and the moving mass (EE bodies, F/T sensors, sphere; kg)."""
    sc = load_scenario("report_translation")
    sc = dataclasses.replace(
        sc, duration=0.3, translation=(), internal_wrench=dataclasses.replace(sc.internal_wrench, squeeze=0.0),
        initial_offset=InitialOffsetConfig(position=(0.0, OFFSET, 0.0)),
    )
    env = CoopImpedanceEnv(scenario=sc, arm_model="ideal", scene_overrides={"timestep": dt})
    r = rollout(env, IdealImpedancePolicy(load_ideal_config("ideal_nullspace"), 2), seed=0)
    sc = env.scene
    return -r.object_position_error[:, 1], r.time, sc.n_arms * (sc.ideal_ee_mass + sc.arm.sensor_mass) + sc.object.mass


def test_ideal_object_impedance_follows_its_second_order_response() -> None:
    """Each rigidly grasped ideal EE is the impedance m e'' + d e' + K e = 0 with the object's weight
    and inertia fed forward, so the held sphere's offset obeys (n m + m_o) e'' + n d e' + n K e = 0
    (n = 2 arms, m = 1 kg (the plant's EE and sensor masses), m_o = 0.1 kg; K = 1000 N/m, d = 63.25 N s/m:
    4.9 Hz, zeta 0.98). Its closed
    form is matched to first order in dt (integration error only; the welds' micrometre compliance
    is far below it)."""
    cfg = load_ideal_config("ideal_nullspace")
    n = 2
    errors = {}
    for dt in (1e-3, 5e-4):
        e, t, mass = _ideal_offset_response(dt)
        exact = _second_order(mass, n * cfg.damping_translation, n * cfg.stiffness_translation,
                              np.array([OFFSET]), t)[:, 0]
        assert abs(e[-1]) < 0.02 * OFFSET  # it settled (0.3 s is 1.5 periods of 4.9 Hz at zeta 0.98)
        errors[dt] = float(np.abs(e - exact).max()) / OFFSET
    _assert_first_order(errors)
    assert errors[1e-3] < 0.015, errors  # ~1 % at 1 ms


# --- the cascade's object impedance: x_od from the commanded trajectory -------------------------------
V_STEP = 0.01  # [m/s] commanded velocity step along y


def _at_rest(scenario: str, controller: str, dt: float) -> tuple[CoopImpedanceEnv, CascadeController, dict, np.ndarray]:
    """The env of ``scenario`` at control period dt after reset, the controller ``controller`` for it, the
    observation layout and the reset observation as float64 (the open-loop tests edit it)."""
    env = CoopImpedanceEnv(scenario=scenario, scene_overrides={"timestep": dt})
    obs0, _ = env.reset(seed=0)
    ctrl = CascadeController(dataclasses.replace(load_controller_config(controller), timestep=dt), env.n_arms)
    return env, ctrl, env.obs_layout.slices, obs0.astype(float)


def _object_loop(dt: float, duration: float = 0.2) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """The cascade's object impedance (motion_object) at control period dt, fed observations of a
    commanded velocity step V_STEP along y at t_s = dt/2 (between samples; no contact). Returns
    x_od,y(t_k) and x_oc,y(t_k) for k >= 1, and the y gains D_o, B_o, S_o."""
    _, ctrl, lay, obs = _at_rest("free_motion_motion_only", "motion_object", dt)
    p0 = obs[lay["ref_pos"]].copy()
    obs[lay["ref_vel"]] = obs[lay["ref_acc"]] = 0.0
    od = ctrl.views["tp"][SLOT_OD]
    x_od, x_oc = [], []
    for k in range(round(duration / dt) + 1):
        if k:
            obs[lay["ref_pos"]] = p0 + np.array([0.0, V_STEP * (k * dt - dt / 2), 0.0])
            obs[lay["ref_vel"]] = [0.0, V_STEP, 0.0]
            x_od.append(od[1])  # x_od(t_k): the previous step ends by integrating it to t_k
            x_oc.append(obs[lay["ref_pos"]][1])
        ctrl.compute(obs)
    gains = {"D": ctrl.config.object.inertia[1], "B": float(ctrl.config.b_o()[1]), "S": float(ctrl.config.s_o()[1])}
    return np.array(x_od), np.array(x_oc), gains


def test_cascade_object_loop_matches_its_discrete_law_and_closed_form() -> None:
    """Out of contact the object impedance (T5.1, f_d = f_c = 0) is D_o e'' + B_o e' + S_o e = 0 for
    e = x_od - x_oc. x_od is integrated from the commanded acceleration (zero here), so a commanded
    velocity step V starts e = 0, e' = -V. The kernel's x_od equals the semi-implicit Euler recurrence
    a_od = (B_o (v_oc - v_od) + S_o (x_oc - x_od)) / D_o to round-off (1e-15 m against a 0.11 mm peak), and
    that recurrence the closed form e(t) to first order in dt."""
    errors = {}
    for dt in (1e-3, 5e-4):
        x_od, x_oc, g = _object_loop(dt)
        law = np.empty_like(x_od)
        x, vel = x_od[0], 0.0  # x_od(t_1) = x_oc(t_0) at rest: the first step initialises x_od = x_oc
        for k in range(len(law)):
            law[k] = x
            acc = (g["B"] * (V_STEP - vel) + g["S"] * (x_oc[k] - x)) / g["D"]
            vel += dt * acc
            x += dt * vel
        np.testing.assert_allclose(x_od, law, rtol=0.0, atol=1e-15)
        tau = dt * np.arange(1, len(law) + 1) - dt / 2  # time since the step
        a = np.array([[0.0, 1.0], [-g["S"] / g["D"], -g["B"] / g["D"]]])
        exact = np.array([(scipy.linalg.expm(a * t) @ np.array([0.0, -V_STEP]))[0] for t in tau])
        e = x_od - x_oc
        assert np.abs(e).max() > 0.5 * np.abs(exact).max() > 1e-5  # the lag is there (0.11 mm peak)
        errors[dt] = float(np.abs(e - exact).max() / np.abs(exact).max())
    _assert_first_order(errors)


# --- the cascade's internal impedance: x_ir from a constant internal-force error ----------------------
def _internal_loop(dt: float, squeeze: float = 0.05, duration: float = 0.3) -> tuple[np.ndarray, ...]:
    """The cascade's internal impedance (motion_internal, hand frame) of arm 0 at control period dt,
    fed a constant observation: the arms at rest at the grasp, the sensors reading an extra squeeze of
    ``squeeze`` N along the grasp axis. Returns e_k = x_ir - x_id of arm 0 (position; orientation
    error e(R_id, R_ir)) at t_k, k >= 1 (T, 6), and the tuned D_i^-1, B_i, S_i and the internal force
    error dh = h_Id - h_I (6,)."""
    env, ctrl, lay, obs = _at_rest("free_motion_internal", "motion_internal", dt)
    obs[lay["wrench"]][1] -= squeeze  # arm 0 at +y pushes the object towards -y
    obs[lay["wrench"]][7] += squeeze
    v = ctrl.views
    sd, sr = slot_id(0), 2 + env.n_arms
    out = []
    for k in range(round(duration / dt) + 1):
        if k:
            out.append(np.concatenate([v["tp"][sr] - v["tp"][sd], orientation_error(v["tr"][sd], v["tr"][sr])]))
        ctrl.compute(obs)
    dh = obs[lay["ref_internal_wrench"]][:6] - v["hfilt"][0]
    return np.array(out), v["dinv"][0].copy(), v["bimp"][0].copy(), v["simp"][0].copy(), dh


def test_cascade_internal_loop_matches_its_closed_form() -> None:
    """With the arms still, the internal impedance (T3.33) is D_i e'' + B_i e' + S_i e = dh for the
    offset e = x_ir - x_id of the reference frame, from rest; D_i, B_i, S_i are the 6x6 T4.14-T4.17
    tuning at q_i0 (coupled translation and rotation). The kernel's e follows the closed form
    e(t) = [I 0] (expm(A t) - I) A^-1 [0; D_i^-1 dh] (tending to S_i^-1 dh) to first order in dt
    (the orientation error is the small-angle e(R_id, R_ir), a few mrad here: its nonlinearity is
    O(1e-5) relative, far below the integration error)."""
    errors = {}
    for dt in (1e-3, 5e-4):
        e, dinv, b, s, dh = _internal_loop(dt)
        assert np.abs(dh[1]) > 0.04  # the squeeze is seen as an internal force error
        d = np.linalg.inv(dinv)
        t = dt * np.arange(1, len(e) + 1)
        exact = _second_order(d, b, s, np.zeros(6), t, force=dh)
        scale = np.abs(exact).max(axis=0)  # per component (m, rad)
        assert np.abs(exact[-1]).max() > 0.5 * np.abs(np.linalg.solve(s, dh)).max()  # well under way to S^-1 dh
        errors[dt] = float((np.abs(e - exact) / scale).max())
    _assert_first_order(errors)


def _errors_table() -> str:
    """The measured errors against the closed forms at dt = 1, 0.5, 0.25 ms (docs/scenarios.md)."""
    cfg = load_ideal_config("ideal_nullspace")
    rows = {"ideal object impedance": [], "cascade object loop": [], "cascade internal loop": []}
    for dt in (1e-3, 5e-4, 2.5e-4):
        e, t, mass = _ideal_offset_response(dt)
        exact = _second_order(mass, 2 * cfg.damping_translation, 2 * cfg.stiffness_translation, np.array([OFFSET]), t)
        rows["ideal object impedance"].append(np.abs(e - exact[:, 0]).max() / OFFSET)
        x_od, x_oc, g = _object_loop(dt)
        a = np.array([[0.0, 1.0], [-g["S"] / g["D"], -g["B"] / g["D"]]])
        tau = dt * np.arange(1, len(x_od) + 1) - dt / 2
        ex = np.array([(scipy.linalg.expm(a * s) @ np.array([0.0, -V_STEP]))[0] for s in tau])
        rows["cascade object loop"].append(np.abs(x_od - x_oc - ex).max() / np.abs(ex).max())
        e6, dinv, b, s6, dh = _internal_loop(dt)
        ex6 = _second_order(np.linalg.inv(dinv), b, s6, np.zeros(6), dt * np.arange(1, len(e6) + 1), force=dh)
        rows["cascade internal loop"].append((np.abs(e6 - ex6) / np.abs(ex6).max(axis=0)).max())
    lines = ["| loop | dt 1 ms | dt 0.5 ms | dt 0.25 ms |", "|---|---|---|---|"]
    lines += [f"| {k} | " + " | ".join(f"{100 * v:.3g}%" for v in vals) + " |" for k, vals in rows.items()]
    return "\n".join(lines)


if __name__ == "__main__":  # python tests/test_closed_form.py: the error table of docs/scenarios.md
    print(_errors_table())
