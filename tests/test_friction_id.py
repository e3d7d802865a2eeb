"""The cascade's online identification of joint friction and link mass (cascade_fid, cascade_mfid,
FrictionIdentificationConfig)."""

from __future__ import annotations

import numpy as np
import pytest
from coop_envs.agents.evaluate import episode
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.baselines.config import FrictionIdentificationConfig

from coop_envs.errors import ConfigError


def _env(base: str, mismatch: str, variant: str = "robust") -> CoopImpedanceResidualEnv:
    cfg = ResidualEnvConfig(base=base, setpoint_channels=("wall",), reward_baseline="none", variant=variant)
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
    """On two joint_friction seeds where the thesis-literal cascade alone ends in "damage", its cascade_fid
    runs to the time limit, and so does the robust cascade without any identification (docs/robust_base.md)."""
    for seed in (109001, 109002):
        assert _run(_env("cascade", "joint_friction", "thesis"), seed)[0] == "damage"
        assert _run(_env("cascade_fid", "joint_friction", "thesis"), seed)[0] == "time_limit"
        assert _run(_env("cascade", "joint_friction"), seed)[0] == "time_limit"


def _contact_phase(base: str, mismatch: str, seed: int) -> tuple[float, float]:
    """(largest contact force [N], mean object z error p_c - p_o [m]) once contact is commanded, zero residual."""
    env = _env(base, mismatch)
    zero = np.zeros(env.action_space.shape, np.float32)
    r = episode(env, lambda obs: zero, seed)
    c = r.time >= env.scenario.contact.ramp.start
    return float(np.linalg.norm(r.contact_force[c], axis=1).max()), float(np.mean(r.object_position_error[c, 2]))


def test_nominal_links_get_no_mass_compensation() -> None:
    """On the nominal plant the link-mass estimate stays inside its dead zone (0.01), so cascade_mfid's
    torques are cascade_fid's bit for bit over the whole episode."""
    _, tau_m, est, _ = _run(_env("cascade_mfid", "nominal"), 2)
    _, tau_f, _, _ = _run(_env("cascade_fid", "nominal"), 2)
    assert np.array_equal(tau_m, tau_f) and max(abs(e[0]) for e in est) < 0.01


def test_alternating_actuator_gains_get_no_mass_compensation() -> None:
    """actuator_gain (motor gains +-10% alternating over the joints) biases the shared link-mass
    estimate, but the per-joint estimates disagree in sign, so cascade_mfid's torques are cascade_fid's
    bit for bit."""
    _, tau_m, est, _ = _run(_env("cascade_mfid", "actuator_gain"), 3)
    _, tau_f, _, _ = _run(_env("cascade_fid", "actuator_gain"), 3)
    assert max(abs(e[0]) for e in est) > 0.01 and np.array_equal(tau_m, tau_f)


def test_mass_compensation_brings_heavy_links_to_the_wall() -> None:
    """heavy_links (links x1.2): cascade_pi_fid's object stays > 3 mm short of the commanded z and never
    touches the wall; with the identified link mass compensated (cascade_pi_mfid) it touches, with the
    mean z error under 1 mm."""
    f_fid, dz_fid = _contact_phase("cascade_pi_fid", "heavy_links", 0)
    f_mfid, dz_mfid = _contact_phase("cascade_pi_mfid", "heavy_links", 0)
    assert f_fid < 0.1 and dz_fid > 3e-3, (f_fid, dz_fid)
    assert f_mfid > 1.0 and abs(dz_mfid) < 1e-3, (f_mfid, dz_mfid)


@pytest.mark.parametrize("field", ["mass_dead_zone", "max_mass_compensation", "mass_excitation"])
def test_mass_compensation_config_rejects_negative_values(field: str) -> None:
    """A negative dead zone or bound of the link-mass compensation is refused, naming the field."""
    with pytest.raises(ConfigError, match=f"friction_identification.{field}: expected a number >= 0"):
        FrictionIdentificationConfig(**{field: -0.1})


def test_mass_compensation_config_needs_a_joint_and_a_finite_memory() -> None:
    """A consensus over fewer than one joint, and a compensation without forgetting (whose excitation
    test has no memory length), are refused."""
    with pytest.raises(ConfigError, match="mass_min_joints: expected an integer >= 1, got 0"):
        FrictionIdentificationConfig(mass_min_joints=0)
    with pytest.raises(ConfigError, match=r"forgetting: expected a number in \(0, 1\) with max_mass_compensation"):
        FrictionIdentificationConfig(forgetting=1.0, max_mass_compensation=0.5)
