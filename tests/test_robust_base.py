"""The robust variant of the cascade (controller_variant "robust"): physical margins against unmodelled
joint torques, the discrete-loop method behind its joint-space floor, the internal-reference bound, and
the link-mass dead zone as a threshold."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.baselines import kernel
from coop_envs.baselines.cascade import CascadeController, CascadePolicy
from coop_envs.baselines.config import (
    CONSISTENT_JOINT_FLOOR,
    ROBUST_JOINT_FLOOR,
    ROBUST_REFERENCE_BOUND,
    CascadeConfig,
    controller_variant,
    load_controller_config,
)
from coop_envs.baselines.robustness import _episode, discrete_joint_radius

from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError

SCENARIO = "wall_all_loops"
WRIST_PITCH = 4  # joint 5 (index 4): the Philips arm's lightest joint


@pytest.fixture(scope="module")
def env() -> CoopImpedanceEnv:
    return CoopImpedanceEnv(scenario=SCENARIO)


def _variant(name: str) -> CascadeConfig:
    return controller_variant(load_controller_config("all_loops"), name)


def test_variants_thesis_is_the_config_and_robust_sets_the_three_options() -> None:
    base = load_controller_config("all_loops")
    assert controller_variant(base, "thesis") is base
    rob = controller_variant(base, "robust")
    assert rob.orientation_error == "log"
    assert (rob.motion.joint_stiffness, rob.motion.joint_damping) == ROBUST_JOINT_FLOOR
    assert rob.internal.reference_bound == ROBUST_REFERENCE_BOUND
    assert dataclasses.replace(rob, orientation_error="thesis", motion=base.motion, internal=base.internal) == base
    assert rob.motion.joint_floor_consistent == "none"
    con = controller_variant(base, "robust-consistent")
    assert (con.motion.joint_stiffness, con.motion.joint_damping) == CONSISTENT_JOINT_FLOOR
    assert con.motion.joint_floor_consistent == "all"
    assert dataclasses.replace(con, motion=rob.motion) == rob
    with pytest.raises(ConfigError, match="variant: expected one of"):
        controller_variant(base, "fast")


@pytest.mark.parametrize(("torque", "variant"), [(0.5, "robust"), (-0.5, "robust"), (0.5, "robust-consistent"),
                                                  (-0.5, "robust-consistent")])
def test_half_a_newton_metre_on_the_wrist_ends_the_thesis_cascade_not_the_robust_one(
    env: CoopImpedanceEnv, torque: float, variant: str
) -> None:
    """A constant unmodelled 0.5 N m on arm 0's wrist pitch: the thesis-literal cascade's episode ends in
    its first 0.1 s; the robust one runs to the time limit, its reference windup held by the bound."""
    dof = int(env.physics.arm_dof[0, WRIST_PITCH])
    thesis = _episode(env, _variant("thesis"), dof, torque, 0)
    robust = _episode(env, _variant(variant), dof, torque, 0)
    assert thesis.ended and thesis.steps < 100, thesis
    assert not robust.ended and robust.steps == 1500 and robust.windup < ROBUST_REFERENCE_BOUND[1] + 1e-3, robust


def test_reference_bound_holds_the_windup(env: CoopImpedanceEnv) -> None:
    """Under 0.5 N m on the wrist pitch the internal reference turns 0.26 rad from the desired one without a
    bound; a 0.15 rad bound holds it there (to one step's motion), whatever the episode's outcome."""
    dof = int(env.physics.arm_dof[0, WRIST_PITCH])
    rob = _variant("robust")
    free = dataclasses.replace(rob, internal=dataclasses.replace(rob.internal, reference_bound=(0.0, 0.0)))
    tight = dataclasses.replace(rob, internal=dataclasses.replace(rob.internal, reference_bound=(0.1, 0.15)))
    assert _episode(env, free, dof, 0.5, 0).windup > 0.2
    held = _episode(env, tight, dof, 0.5, 0)
    assert held.steps > 100 and held.windup < 0.15 + 0.01, held


def test_discrete_joint_radius_is_the_decay_of_the_simulated_recursion() -> None:
    """discrete_joint_radius against the scalar recursion it describes, simulated: |q_k| decays as rho^k."""
    cfg = _variant("robust")
    m, dt = 1.39e-4, 1e-3
    for delay in (0, 1, 2):
        rho = discrete_joint_radius(m, cfg, delay, dt)
        w2 = max(cfg.motion.kp) + cfg.motion.joint_stiffness / m
        c = max(cfg.motion.kv) + cfg.motion.joint_damping / m
        q, v = [1.0] * (delay + 1), [0.0] * (delay + 1)
        for _ in range(400):
            a = -(w2 * q[-1 - delay] + c * v[-1 - delay])
            v.append(v[-1] + dt * a)
            q.append(q[-1] + dt * v[-1])
        amp = max(abs(x) for x in q[-20:])
        assert abs(amp ** (1 / (len(q) - 20)) - rho) < 0.02, (delay, rho, amp)


@pytest.mark.parametrize("arm_model", ["philips", "panda", "ur5"])
def test_robust_floor_keeps_every_joint_stable_at_q0(arm_model: str) -> None:
    """Every joint's discrete closed loop (diagonal of the model's M(q0), 1 kHz) with the floor has spectral
    radius below 1 with up to two steps of feedback delay, and no larger than under the thesis's gains alone
    (the floor never slows a joint's slowest mode)."""
    env = CoopImpedanceEnv(scenario=SCENARIO, arm_model=None if arm_model == "philips" else arm_model)
    cfg = _variant("robust").for_scene(env.scene)
    pol = CascadePolicy(cfg, env.n_arms)
    obs, _ = env.reset(seed=0)
    pol.act(obs)
    thesis = _variant("thesis")
    for m in np.diag(pol.controller.views["mm"][0]):
        for delay in (0, 1, 2):
            rho = discrete_joint_radius(float(m), cfg, delay, cfg.timestep)
            assert rho < 1.0 and rho <= discrete_joint_radius(float(m), thesis, delay, cfg.timestep) + 1e-6, (m, delay)


def test_mass_dead_zone_is_a_threshold_not_a_shrinkage() -> None:
    """Three agreeing per-joint estimates: within the dead zone m = 0; above it m is the least estimate
    itself (the earlier soft threshold gave least - dead zone); disagreeing signs give 0."""
    fp = np.zeros(kernel.FP_SIZE)
    fp[kernel.FP_FID_DM], fp[kernel.FP_FID_MMAX], fp[kernel.FP_FID_MINFO], fp[kernel.FP_FID_MJOINTS] = 0.01, 0.5, 1.0, 3
    fid = np.zeros((2, 6))
    fid[1] = 0.5  # information 1 / P = 2 >= 1 on every joint
    fid[0] = [0.2, 0.25, 0.198, 0.3, 0.22, 0.21]
    assert kernel._mass_compensation(fp, fid, 6) == pytest.approx(0.198)
    fid[0] = [0.005, 0.2, 0.3, 0.3, 0.3, 0.3]
    assert kernel._mass_compensation(fp, fid, 6) == 0.0
    fid[0] = [-0.2, 0.2, 0.3, 0.3, 0.3, 0.3]
    assert kernel._mass_compensation(fp, fid, 6) == 0.0


def test_version_ids_select_the_base_and_the_reset() -> None:
    """-v1 (the class defaults): the robust base and the rest reset; -v0: the thesis-literal base and the
    previous reset (docs/versioning.md)."""
    import gymnasium as gym

    v0, v1 = gym.make("CoopImpedanceResidual-v0").unwrapped, gym.make("CoopImpedanceResidual-v1").unwrapped
    assert ResidualEnvConfig().variant == "robust"
    assert CoopImpedanceResidualEnv().controller_config.orientation_error == "log"
    assert v1.controller_config.orientation_error == "log" and v1.rest_reset and v1.inner.rest_reset
    assert v0.controller_config.orientation_error == "thesis" and not v0.inner.rest_reset
    assert v0.controller_config.motion.joint_stiffness == 0.0
    p0, p1 = gym.make("CoopImpedance-v0").unwrapped, gym.make("CoopImpedance-v1").unwrapped
    assert not p0.rest_reset and not p0.same_instant_ee and p1.rest_reset and p1.same_instant_ee


def _floor(cfg: CascadeConfig, k: float, d: float, consistent: str) -> CascadeConfig:
    return dataclasses.replace(cfg, motion=dataclasses.replace(
        cfg.motion, joint_stiffness=k, joint_damping=d, joint_floor_consistent=consistent))


@pytest.mark.parametrize("consistent", ["none", "all"])
def test_consistent_floor_pulls_the_object_back_as_one_body(env: CoopImpedanceEnv, consistent: str) -> None:
    """The floor's torque (the controller with the floor minus without, on the same observations) accelerates
    the EEs by J M^-1 tau, M the plant's joint inertia (MuJoCo's). At the first step its error is the initial
    object offset, a rigid-body displacement (to first order in the offset): made consistent, the accelerations
    are one rigid-body motion (same angular acceleration, linear ones differing by alpha x (p_1 - p_2); measured
    to 2% of the accelerations), so the floor squeezes nothing; the plain joint-space floor accelerates the
    hands apart (mismatch 1.7 times the accelerations): its internal wrench. At every step the consistent
    floor's net object wrench is the plain floor's."""
    import mujoco

    from coop_envs.geometry import grasp_matrix

    rob = _variant("robust").for_scene(env.scene)
    k, d = CONSISTENT_JOINT_FLOOR
    on, plain, off = (CascadeController(c, 2) for c in (_floor(rob, k, d, consistent), _floor(rob, k, d, "none"),
                                                         _floor(rob, 0.0, 0.0, "none")))
    pol = CascadePolicy(rob, 2)
    obs, _ = env.reset(seed=0)
    pol.reset(0)
    ph, lay = env.physics, env.obs_layout.slices
    full = np.zeros((ph.model.nv, ph.model.nv))
    for step in range(20):
        tau_0 = off.compute(obs).copy()  # each compute advances its controller's state: once per step
        tau_f, tau_p = ((c.compute(obs) - tau_0).reshape(2, 6) for c in (on, plain))
        jac, p = on.views["jac"], on.views["p"]
        if step == 0:
            mujoco.mj_fullM(ph.model, ph.data, full)
            acc = [jac[i] @ np.linalg.solve(full[np.ix_(ph.arm_dof[i], ph.arm_dof[i])], tau_f[i]) for i in range(2)]
            alpha = acc[0][3:]
            rigid = np.concatenate([acc[0][:3] - acc[1][:3] - np.cross(alpha, p[0] - p[1]), alpha - acc[1][3:]])
            worst, scale = float(np.abs(rigid).max()), float(np.abs(np.concatenate(acc)).max())
            assert scale > 1.0  # [m/s^2, rad/s^2]: the floor pulls the offset object back
            assert (worst < 0.05 * scale) if consistent == "all" else (worst > scale), (worst, scale)
        g = grasp_matrix(p - obs[lay["object_pos"]])
        wrench = [np.concatenate([np.linalg.solve(jac[i].T, t[i]) for i in range(2)]) for t in (tau_f, tau_p)]
        np.testing.assert_allclose(g @ wrench[0], g @ wrench[1], atol=1e-9 * np.abs(wrench[1]).max())
        obs, *_ = env.step(pol.act(obs))


def _nominal_errors(cfg: CascadeConfig, seeds: list[int]) -> tuple[float, float]:
    from coop_envs.agents.evaluate import episode, episode_scorer, zero_policy

    env = CoopImpedanceResidualEnv(mismatch="nominal", record=True, controller=cfg)
    score, act = episode_scorer(env), zero_policy(env.action_space.shape)
    ms = [score(episode(env, act, s)) for s in seeds]
    return (float(np.mean([m["contact_force_error_rms_horizon"] for m in ms])),
            float(np.mean([m["internal_wrench_error_rms_horizon"] for m in ms])))


def test_consistent_floor_no_worse_than_thesis_on_the_nominal_plant() -> None:
    """Three nominal wall_all_loops episodes (seeds 1000-1002, zero residual): robust-consistent's whole-episode
    contact-force and internal-wrench RMS errors are no larger than the thesis-gains cascade's. With its floor
    not made consistent (same k, d) the internal wrench is far larger: the cause that was isolated."""
    seeds = [1000, 1001, 1002]
    cf_t, iw_t = _nominal_errors(_variant("thesis"), seeds)
    cf_r, iw_r = _nominal_errors(_variant("robust-consistent"), seeds)
    _, iw_plain = _nominal_errors(_floor(_variant("robust-consistent"), *CONSISTENT_JOINT_FLOOR, "none"), seeds)
    assert cf_r <= cf_t and iw_r <= iw_t, (cf_r, cf_t, iw_r, iw_t)
    assert iw_plain > 1.3 * iw_t, (iw_plain, iw_t)


@pytest.mark.parametrize(("option", "good", "bad", "python_message"), [
    ("joint_floor_consistent", "all", "rigid", "expected 'none', 'stiffness' or 'all'"),
    ("wrench_feedforward", "desired_contact", "desired_force", "expected 'measured'"),
])
def test_motion_option_from_strict_yaml(tmp_path: Path, option: str, good: str, bad: str, python_message: str) -> None:
    """The motion loop's options load from a controller YAML; an unknown value is rejected by name, in YAML and
    in Python."""
    good_yaml, bad_yaml = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good_yaml.write_text(f"name: good\nmotion: {{{option}: {good}}}\n")
    bad_yaml.write_text(f"name: bad\nmotion: {{{option}: {bad}}}\n")
    assert getattr(load_controller_config(good_yaml).motion, option) == good
    with pytest.raises(ConfigError, match=f"{option}: expected one of"):
        load_controller_config(bad_yaml)
    with pytest.raises(ConfigError, match=f"{option}: {python_message}"):
        dataclasses.replace(load_controller_config("all_loops").motion, **{option: bad})


@pytest.mark.parametrize("base", ["cascade", "cascade_pi_mfid"])
def test_consistent_floor_fused_loop_bit_identical(base: str, assert_same_steps: Callable[..., None]) -> None:
    """robust-consistent (with the identification's previous torques corrected too, cascade_pi_mfid) in the
    fused compiled loop equals the Python loop, bit for bit, under random joint-torque residuals."""
    from coop_envs.agents.evaluate import baseline_controller
    from test_fused import _decisions

    cfg = baseline_controller(base, _variant("robust-consistent"))
    kw = {"mismatch": "heavy_links", "controller": cfg}
    assert_same_steps(_decisions(True, 6, 3, 0.5, **kw), _decisions(False, 6, 3, 0.5, **kw))
