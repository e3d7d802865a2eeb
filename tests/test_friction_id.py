"""The cascade's online joint-friction identification (cascade_fid, FrictionIdentificationConfig)."""

from __future__ import annotations

import numpy as np
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig


def _env(base: str, mismatch: str) -> CoopImpedanceResidualEnv:
    cfg = ResidualEnvConfig(base=base, setpoint_channels=("wall",), reward_baseline="none")
    return CoopImpedanceResidualEnv(cfg, mismatch=mismatch, record=True)


def _run(env: CoopImpedanceResidualEnv, seed: int) -> tuple[str, np.ndarray, list[np.ndarray], list[bool]]:
    """One zero-action episode: termination reason, the trace's torques, the estimate and the
    contact command after every decision."""
    env.reset(seed=seed)
    zero = np.zeros(env.action_space.shape, np.float32)
    torques, estimates, contact, done, info = [], [], [], False, {}
    while not done:
        _, _, terminated, truncated, info = env.step(zero)
        torques.append(info["trace"]["torque"])
        estimates.append(env.base_policy.controller.friction_estimate.copy())
        contact.append(env._contact)
        done = terminated or truncated
    return str(info["termination_reason"]), np.concatenate(torques), estimates, contact


def test_identification_recovers_friction_and_link_mass() -> None:
    """Before contact is commanded the estimate reaches the plant's joint friction (0.05 N m s/rad,
    0.005 N m) within 10% / 20% on joint_friction, and the link-mass factor 1.2 within 0.01 on
    heavy_links (b there within 0.005 of 0)."""
    _, _, est, contact = _run(_env("cascade_fid", "joint_friction"), 0)
    last_free = est[contact.index(True) - 1]
    assert abs(last_free[1] - 0.05) < 0.005 and abs(last_free[2] - 0.005) < 0.001, last_free
    _, _, est, contact = _run(_env("cascade_fid", "heavy_links"), 0)
    last_free = est[contact.index(True) - 1]
    assert abs(last_free[0] - 0.2) < 0.01 and abs(last_free[1]) < 0.005, last_free


def test_identification_is_frozen_while_contact_is_commanded() -> None:
    """Once contact is commanded the estimate no longer changes (it is held to the end)."""
    _, _, est, contact = _run(_env("cascade_fid", "joint_friction"), 1)
    k = contact.index(True)
    assert all(np.array_equal(e, est[k]) for e in est[k:])


def test_nominal_plant_rollout_is_the_cascade_bit_for_bit() -> None:
    """On the nominal plant the estimate stays inside the dead zone, so cascade_fid's torques are the
    cascade's bit for bit over the whole episode."""
    reason, tau_fid, est, _ = _run(_env("cascade_fid", "nominal"), 2)
    _, tau, _, _ = _run(_env("cascade", "nominal"), 2)
    assert reason == "time_limit" and np.array_equal(tau_fid, tau)
    assert max(abs(e[1]) for e in est) < 0.02 and max(abs(e[2]) for e in est) < 0.002


def test_compensation_stops_the_joint_friction_damage() -> None:
    """On two joint_friction seeds where the cascade alone ends in "damage", cascade_fid runs to the
    time limit (docs/residual_rl.md, compensation table)."""
    for seed in (109001, 109002):
        assert _run(_env("cascade", "joint_friction"), seed)[0] == "damage"
        assert _run(_env("cascade_fid", "joint_friction"), seed)[0] == "time_limit"
