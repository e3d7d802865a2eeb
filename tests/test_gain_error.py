"""Plant motor gain errors and the wrench feedforward (MotionLoopConfig.wrench_feedforward,
docs/robust_base.md "Motor gain errors"): with the measured contact force fed forward, a uniform motor gain g
feeds (g - 1) of the wall's force back positively; fed forward as desired, it does not."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest
from coop_envs.baselines.config import CascadeConfig, controller_variant, load_controller_config
from coop_envs.baselines.robustness import _episode

from coop_envs.env import CoopImpedanceEnv


def _variant(name: str) -> CascadeConfig:
    return controller_variant(load_controller_config("all_loops"), name)


def test_contact_ff_variant_is_robust_with_the_desired_contact_force_fed_forward() -> None:
    rob, ff = _variant("robust"), _variant("robust-contact-ff")
    assert rob.motion.wrench_feedforward == "measured" and ff.motion.wrench_feedforward == "desired_contact"
    assert dataclasses.replace(ff, motion=rob.motion) == rob


@pytest.fixture(scope="module")
def env() -> CoopImpedanceEnv:
    return CoopImpedanceEnv(scenario="wall_all_loops")


def test_twelve_percent_motor_gain_ends_the_robust_cascade_not_the_contact_ff_one(env: CoopImpedanceEnv) -> None:
    """Every plant motor 12% too strong (MuJoCo actuator_gear, the controller assumes ideal motors), nominal
    wall_all_loops, seed 0: the robust cascade (measured wrench fed forward) ends the episode in contact; with the
    desired contact force fed forward it runs to the time limit."""
    gear = env.physics.model.actuator_gear
    try:
        gear[:, 0] = 1.12
        robust = _episode(env, _variant("robust"), None, 0.0, 0)
        ff = _episode(env, _variant("robust-contact-ff"), None, 0.0, 0)
    finally:
        gear[:, 0] = 1.0
    assert robust.ended and robust.steps > 500, robust  # after the contact command starts at 0.5 s
    assert not ff.ended and ff.steps == 1500, ff


def test_contact_ff_fused_loop_bit_identical(assert_same_steps: Callable[..., None]) -> None:
    """robust-contact-ff in the fused compiled loop equals the Python loop, bit for bit, through the contact phase
    (contact commanded from 0.5 s, 35 decisions = 0.7 s) on the alternating +-10% motor gains, under random
    joint-torque residuals; the contact force is fed forward as desired in those steps (the plant touches)."""
    from test_fused import _decisions

    kw = {"mismatch": "actuator_gain", "controller": _variant("robust-contact-ff")}
    fast = _decisions(True, 35, 3, 0.05, **kw)
    assert_same_steps(fast, _decisions(False, 35, 3, 0.05, **kw))
    assert max(float(np.abs(step[4]["contact_force"]).max()) for step in fast[1:36]) > 1.0


@pytest.mark.parametrize("variant", ["robust-contact-ff", "robust-consistent"])
def test_consistent_distributions_on_a_redundant_arm(variant: str) -> None:
    """On the 7-joint Panda the consistent distributions (contact feedforward, consistent floor) hold each arm's
    EE inertia Lambda_i = (J M^-1 J^T)^-1 (6x6 of the 7x7 scratch; the copy once failed for 7 joints), equal to
    numpy's from the controller's own J and M; the torques stay finite."""
    from coop_envs.baselines.cascade import CascadePolicy

    env = CoopImpedanceEnv(scenario="wall_all_loops", arm_model="panda")
    pol = CascadePolicy(_variant(variant).for_scene(env.scene), env.n_arms)
    obs, _ = env.reset(seed=0)
    pol.reset(0)
    for _ in range(20):
        obs, *_ = env.step(pol.act(obs))
    views = pol.controller.views
    assert np.all(np.isfinite(pol.controller.tau))
    for i in range(env.n_arms):
        jac, mm = views["jac"][i], views["mm"][i]
        lam = np.linalg.inv(jac @ np.linalg.solve(mm, jac.T))
        np.testing.assert_allclose(views["floor_m"][i, 0], lam, rtol=1e-9, atol=1e-9 * np.abs(lam).max())
    env.close()
