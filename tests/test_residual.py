"""Tests of the residual env's identification observation, counterfactual reward, curriculum and the
do-no-harm selection of training."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.counterfactual import stepped_twin_episode, twin_episode
from coop_envs.agents.evaluate import Validator, load_policy
from coop_envs.agents.mismatch import GROUPS, PlantMismatch, load_mismatch
from coop_envs.agents.residual_env import (
    CoopImpedanceResidualEnv,
    CurriculumConfig,
    ResidualEnvConfig,
    SetpointScales,
    residual_observation_layout,
)
from coop_envs.agents.train import TrainConfig, train
from coop_envs.baselines.fused import RESIDUAL_TERMS

from coop_envs.errors import ConfigError
from coop_envs.params import load_scene


def _rollout(env: CoopImpedanceResidualEnv, seed: int, n: int, action: np.ndarray | None = None) -> list:
    obs, _ = env.reset(seed=seed)
    out = [(obs, None)]
    a = np.zeros(env.action_space.shape, np.float32) if action is None else action
    for _ in range(n):
        obs, _, term, trunc, info = env.step(a)
        out.append((obs, info))
        if term or trunc:
            break
    return out


def test_counterfactual_reward_is_zero_for_the_base_and_negative_for_harm() -> None:
    """Zero action: every tracking term is exactly 0 (the base's own rollout); a constant residual scores < 0."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(mismatch="randomized"))
    for _, info in _rollout(env, 3, 30)[1:]:
        assert all(info["reward_terms"][t] == 0.0 for t in ("internal_wrench", "contact_force", "pose"))
    harm = np.full(env.action_space.shape, 0.3, np.float32)
    total = sum(info["reward_terms"]["internal_wrench"] + info["reward_terms"]["pose"]
                for _, info in _rollout(env, 3, 30, harm)[1:])
    assert total < 0.0


def test_setpoint_dead_band_zeroes_small_actions_and_rescales_the_rest() -> None:
    """setpoint.deadband 0.05: an action of 0.04 on every channel leaves the plant exactly on the base's
    rollout (every counterfactual tracking term 0.0); 0.5 decodes to (0.5 - 0.05) / 0.95 of the bound."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(setpoint=SetpointScales(deadband=0.05)))
    small = np.full(env.action_space.shape, 0.04, np.float32)
    for _, info in _rollout(env, 2, 20, small)[1:]:
        assert all(info["reward_terms"][t] == 0.0 for t in ("internal_wrench", "contact_force", "pose"))
    env.reset(seed=2)
    d_pose, _, gains, _, _ = env.decode_setpoint(np.full(env.action_space.shape, 0.5))
    assert d_pose[0] == pytest.approx(0.001 * 0.45 / 0.95, rel=1e-12)
    assert gains[1] == pytest.approx(2.0 ** (0.45 / 0.95), rel=1e-12)
    with pytest.raises(ConfigError, match="deadband"):
        SetpointScales(deadband=1.0)


def test_wall_channels_hold_only_the_gated_wall_set_points() -> None:
    """setpoint_channels ['wall']: a 2-float action that moves only d_pose z and the S_env factor, both
    zero until contact is commanded (free phase exactly the base's); bad channel sets are rejected."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(setpoint_channels=("wall",)))
    assert env.action_space.shape == (2,)
    a = np.array([0.5, -1.0], np.float32)
    for _, info in _rollout(env, 4, 10, a)[1:]:  # wall_all_loops commands contact after 0.5 s
        assert not env._contact
        assert all(info["reward_terms"][t] == 0.0 for t in ("internal_wrench", "contact_force", "pose"))
    env._contact = True
    d_pose, d_h, gains, tau, friction = env.decode_setpoint(a)
    assert np.array_equal(d_pose, [0.0, 0.0, 0.0005, 0.0, 0.0, 0.0]) and not d_h.any() and not tau.any()
    assert not friction.any()
    assert np.array_equal(gains, [0.5, 1.0, 1.0, 1.0])
    for bad in (("wall", "pose"), ("nope",), ()):
        with pytest.raises(ConfigError, match="setpoint_channels"):
            ResidualEnvConfig(setpoint_channels=bad)
    with pytest.raises(ConfigError, match=r"variant: expected one of \['robust', 'thesis', 'robust-consistent', "
                       r"'robust-contact-ff'\], got 'robust-ff'"):
        ResidualEnvConfig(variant="robust-ff")  # type: ignore[arg-type]


def test_friction_channel_stops_the_joint_friction_damage() -> None:
    """setpoint_channels ['friction'] on joint_friction over the thesis-literal cascade: the zero action is
    that cascade and ends the episode in "damage"; the constant action that compensates the plant's
    friction (0.05 N m s/rad, 0.005 N m) runs to the time limit; negative a decodes to 0."""
    cfg = ResidualEnvConfig(base="cascade", setpoint_channels=("friction",), reward_baseline="none", variant="thesis")
    env = CoopImpedanceResidualEnv(cfg, mismatch="joint_friction")
    assert env.action_space.shape == (2,)
    env.reset(seed=0)
    assert np.array_equal(env.decode_setpoint(np.array([-0.5, -1.0]))[4], [0.0, 0.0])
    exact = np.array([0.05 / cfg.setpoint.friction_viscous, 0.005 / cfg.setpoint.friction_coulomb], np.float32)
    np.testing.assert_allclose(env.decode_setpoint(exact.astype(float))[4], [0.05, 0.005], rtol=1e-6)
    for seed in (109001, 109002):  # two seeds on which the cascade alone is damaged (compensation table)
        for action, reason in ((np.zeros(2, np.float32), "damage"), (exact, "time_limit")):
            env.reset(seed=seed)
            done, info = False, {}
            while not done:
                _, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            assert info["termination_reason"] == reason, (seed, action)


def test_harm_weight_scales_only_the_harmful_terms() -> None:
    """harm_weight 3: on the same plant, seed and actions, every negative counterfactual term is
    exactly 3 times the symmetric one, every positive term unchanged."""
    envs = [CoopImpedanceResidualEnv(ResidualEnvConfig(mismatch="stiff_wall", harm_weight=w)) for w in (1.0, 3.0)]
    rng = np.random.default_rng(2)
    actions = rng.uniform(-0.5, 0.5, (40, *envs[0].action_space.shape)).astype(np.float32)
    signs = set()
    runs = [[info["reward_terms"] for _, info in _rollout_actions(e, 6, actions)] for e in envs]
    for sym, asym in zip(*runs, strict=True):
        for t in ("internal_wrench", "contact_force", "pose"):
            assert asym[t] == (3.0 * sym[t] if sym[t] < 0.0 else sym[t])
            signs.add(np.sign(sym[t]))
    assert {-1.0, 1.0} <= signs  # both branches were exercised


def _rollout_actions(env: CoopImpedanceResidualEnv, seed: int, actions: np.ndarray) -> list:
    env.reset(seed=seed)
    out = []
    for a in actions:
        *_, term, trunc, info = env.step(a)
        out.append((None, info))
        if term or trunc:
            break
    return out


def test_layout_sizes_follow_the_documented_formula() -> None:
    """94 floats without history/features (the old layout), 83 + A + k(3 + 24 + A) + 13 with them (N = 2)."""
    assert residual_observation_layout(2, 12).size == 94
    for a, k in ((12, 8), (22, 8), (34, 3)):
        assert residual_observation_layout(2, a, k, True).size == 83 + a + k * (3 + 24 + a) + 13
    env = CoopImpedanceResidualEnv()  # the default action space: setpoint, A = 22
    assert env.observation_space.shape == (env.obs_layout.size,) == (510,)


def test_history_window_shifts_by_one_decision() -> None:
    """The window's newest entry becomes the second newest at the next decision (oldest dropped)."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(reward_baseline="none"))
    lay, e = env.obs_layout, env._observation.entry_size
    obs = [o for o, _ in _rollout(env, 1, 6, np.full(env.action_space.shape, 0.1, np.float32))]
    for prev, cur in itertools.pairwise(obs[1:]):
        h0, h1 = lay.get(prev, "history"), lay.get(cur, "history")
        assert np.array_equal(h1[:-e], h0[e:])
    h = lay.get(obs[0], "history").reshape(env.config.history, e)
    assert np.all(h == h[0])  # filled with the reset values


def test_integrals_restart_when_contact_is_commanded() -> None:
    """At the first decision with contact commanded each integral equals that decision's error / decision_hz."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(reward_baseline="none"))
    lay = env.obs_layout
    s = env._observation.scale
    seen = False
    for obs, _ in _rollout(env, 2, 40)[1:]:
        if lay.get(obs, "contact_phase")[0] == 1.0:
            for integral, source in (("pose_error_integral", "pose_error"),
                                     ("internal_wrench_error_integral", "internal_wrench_error")):
                i_val = lay.get(obs * s, integral)
                e_val = lay.get(obs * s, source) / env.config.decision_hz
                assert np.allclose(i_val, e_val, rtol=1e-5, atol=1e-9), integral
            seen = True
            break
        before = obs
    assert seen and np.any(lay.get(before, "pose_error_integral") != 0.0)


def test_curriculum_draws_nominal_and_single_mismatches() -> None:
    """nominal_fraction 1 gives only nominal plants; single_episodes gives exactly one active group."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(
        mismatch="randomized", reward_baseline="none", curriculum=CurriculumConfig(nominal_fraction=1.0)))
    assert all(env.reset(seed=s)[1]["plant"] == PlantMismatch() for s in range(5))
    ranges = load_mismatch("randomized").randomize
    assert ranges is not None
    scene = load_scene()
    rng = np.random.default_rng(0)
    for g in ranges.groups():
        p = ranges.draw(rng, scene, only=g)
        changed = {
            "object_mass": p.object_mass is not None, "link_mass_factor": p.link_mass_factor != 1.0,
            "friction": p.joint_damping > 0, "sensor": p.sensor_noise != PlantMismatch().sensor_noise,
            "wall_stiffness": p.wall_stiffness is not None,
        }
        assert [k for k, v in changed.items() if v] == [g]
    with pytest.raises(ConfigError, match="only"):
        ranges.draw(rng, scene, only="grasp_offset")
    assert set(ranges.groups()) < set(GROUPS)


def test_from_scratch_cannot_have_a_counterfactual() -> None:
    """base 'none' defaults to the raw reward; asking it for a counterfactual is an error."""
    assert not ResidualEnvConfig(base="none", residual="joint_torque").counterfactual
    assert ResidualEnvConfig().counterfactual
    with pytest.raises(ConfigError, match="no base rollout"):
        ResidualEnvConfig(base="none", residual="joint_torque", reward_baseline="counterfactual")


def test_validator_admits_the_base_with_score_zero() -> None:
    """The zero-residual policy is admissible on nominal and scores exactly 0 on the training mix."""
    v = Validator((ResidualEnvConfig(),), "randomized", 1, 0.02)
    shape = CoopImpedanceResidualEnv().action_space.shape
    res = v.run(lambda obs: np.zeros(shape, np.float32))
    assert res["admissible"] and res["score"] == 0.0
    bad = v.run(lambda obs: np.full(shape, 0.5, np.float32))
    assert not bad["admissible"]


def test_do_no_harm_training_with_vecnormalize(tmp_path: Path) -> None:
    """A tiny PPO run on two scenarios with VecNormalize writes eval.json, model.zip (selected) and
    its normalisation statistics; load_policy applies them and predicts."""
    cfg = TrainConfig(
        name="dnh", algorithm="PPO", env=ResidualEnvConfig(mismatch="randomized"),
        scenarios=("wall_all_loops", "free_motion_internal"), total_timesteps=128, n_envs=2, n_steps=32,
        batch_size=32, n_epochs=1, net_arch=(16,), normalize=True, eval_every=64, eval_episodes=1,
        checkpoint_every=64, progress_bar=False, eval_process=False,
    )
    path = train(cfg, tmp_path)
    curve = json.loads((tmp_path / "eval.json").read_text())
    assert curve[0]["decisions"] == 0 and curve[0]["selected"] and curve[0]["score"] == 0.0
    assert {r["scenario"] for r in curve[0]["rows"]} == {"wall_all_loops", "free_motion_internal"}
    assert (tmp_path / "model_vecnormalize.pkl").exists() and (tmp_path / "final_model.zip").exists()
    config, act = load_policy(path)
    assert config.normalize
    env = CoopImpedanceResidualEnv(dataclasses.replace(config.env, reward_baseline="none"))
    assert act(env.reset(seed=0)[0]).shape == env.action_space.shape
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["env_decisions"] >= 128 and run["gradient_steps"] > 0


def test_horizon_metrics_score_early_ends_over_the_whole_scenario() -> None:
    """commanded_force_profile equals the recorded commanded force of a full episode bit for bit, and
    there the *_rms_horizon metrics equal the run RMS; an episode that ends in "damage" before contact
    has run contact-force RMS 0 but the horizon RMS of its commanded force over the steps it missed
    (the thesis-literal cascade on joint_friction, which ends such episodes)."""
    from coop_envs.agents.evaluate import commanded_force_profile, episode_with_info, tracking_metrics

    cfg = ResidualEnvConfig(base="cascade", setpoint_channels=("wall",), reward_baseline="none", variant="thesis")
    env = CoopImpedanceResidualEnv(cfg, mismatch="joint_friction", record=True)
    horizon, start = commanded_force_profile(env), env.scenario.contact.ramp.start
    zero = np.zeros(env.action_space.shape, np.float32)
    full, info = episode_with_info(env, lambda obs: zero, 109000)
    assert info["termination_reason"] == "time_limit"
    assert np.array_equal(np.linalg.norm(full.contact_force_commanded, axis=1), horizon)
    m = tracking_metrics(full, start, horizon)
    assert m["contact_force_error_rms_horizon"] == m["contact_force_error_rms"]
    assert m["internal_wrench_error_rms_horizon"] == m["internal_wrench_error_rms"]
    short, info = episode_with_info(env, lambda obs: zero, 109002)
    assert info["termination_reason"] == "damage" and len(short.time) < horizon.size
    m = tracking_metrics(short, start, horizon)
    assert m["contact_force_error_rms"] == 0.0
    expected = np.sqrt(np.sum(horizon[len(short.time) :] ** 2) / horizon.size)
    assert abs(m["contact_force_error_rms_horizon"] - expected) < 1e-12
    assert m["internal_wrench_error_rms_horizon"] > m["internal_wrench_error_rms"]


@pytest.mark.parametrize("fast", [True, False])
def test_counterfactual_twin_reused_across_plants_equals_a_fresh_twin(fast: bool) -> None:
    """The counterfactual twin, built once and switched to each episode's randomized plant at its reset,
    gives the same observations, rewards and flags bit for bit as a twin built anew for every plant."""
    runs = []
    for fresh in (False, True):
        env = CoopImpedanceResidualEnv(ResidualEnvConfig(residual="joint_torque"), mismatch="randomized", fast=fast)
        rng = np.random.default_rng(3)
        steps, twins, plants = [], [], set()  # the twins themselves: a closed one's id could be reused
        for episode in range(4):
            if fresh and env._counterfactual.twin is not None:
                env._counterfactual.twin.close()
                env._counterfactual.twin = None
            obs, info = env.reset(seed=21 if episode == 0 else None)
            plants.add(info["plant"])
            steps.append((obs, 0.0, False, False))
            for _ in range(10):
                a = rng.uniform(-0.3, 0.3, env.action_space.shape).astype(np.float32)
                obs, reward, term, trunc, _ = env.step(a)
                steps.append((obs, reward, term, trunc))
                if term or trunc:
                    break
            twins.append(env._counterfactual.twin)  # fast path: built at the first decision; reference: at reset
        assert len({id(t) for t in twins}) == (4 if fresh else 1) and len(plants) > 1
        runs.append(steps)
        env.close()
    for (o1, *r1), (o2, *r2) in zip(*runs, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2


@pytest.mark.parametrize(("mismatch", "max_position_error"),
                         [("sensor_noise_bias", 0.1), ("sensor_delay", 0.1), ("nominal", 0.003)])
def test_compiled_twin_episode_equals_the_stepped_twin(mismatch: str, max_position_error: float) -> None:
    """The counterfactual twin's episode in one compiled call (FusedLoop.episode_sums) gives the same
    per-decision tracking terms, contact flags, final plant observation and noise generator state bit
    for bit as the twin stepped decision by decision: with white F/T noise (drawn up front), a sensor
    delay, and an episode that ends at its first decision (position limit)."""
    from coop_envs.task import TerminationLimits

    cfg = ResidualEnvConfig(residual="joint_torque", reward_baseline="none", history=0, features=False,
                            limits=TerminationLimits(max_position_error=max_position_error))
    a, b = (CoopImpedanceResidualEnv(cfg, mismatch=mismatch) for _ in range(2))
    a.reset(seed=5)
    b.reset(seed=5)
    ta, tb = np.zeros((a.decisions_per_episode, 3)), np.zeros((b.decisions_per_episode, 3))
    sums, flags = np.zeros((a.decisions_per_episode, len(RESIDUAL_TERMS))), np.zeros(a.decisions_per_episode, bool)
    ka = twin_episode(a, ta, sums, flags)
    kb, phase = stepped_twin_episode(b, tb)
    assert ka == kb and np.array_equal(ta, tb) and np.array_equal(flags[:ka].astype(int), phase[:kb])
    assert np.array_equal(a.inner._obs32, b.inner._obs32)
    assert a.inner.np_random.bit_generator.state == b.inner.np_random.bit_generator.state
    if max_position_error < 0.1:
        assert ka == 1  # terminated early
    else:
        assert ka == a.decisions_per_episode and 0 < phase.sum() < ka  # both phases seen
        assert np.all(np.isfinite(ta)) and np.all(ta <= 0.0) and np.any(ta < 0.0)


def test_validation_in_another_process_selects_as_in_process(tmp_path: Path) -> None:
    """eval_process: the do-no-harm validation on policy snapshots in a spawned process gives the same
    curve (every evaluation's decisions, metrics, admissibility, score, selection) and the same selected
    model.zip and statistics as the validation in the training process."""
    import zipfile

    cfg = TrainConfig(
        name="dnh", algorithm="PPO", env=ResidualEnvConfig(mismatch="randomized"), total_timesteps=128, n_envs=2,
        n_steps=32, batch_size=32, n_epochs=1, net_arch=(16,), normalize=True, eval_every=64, eval_episodes=1,
        checkpoint_every=64, progress_bar=False, fallback_sigma=6.0,
    )
    curves, models = [], []
    for eval_process in (False, True):
        out = tmp_path / str(eval_process)
        train(dataclasses.replace(cfg, eval_process=eval_process), out)
        curve = json.loads((out / "eval.json").read_text())
        curves.append([{k: v for k, v in r.items() if not k.endswith("time_s")} for r in curve])
        with zipfile.ZipFile(out / "model.zip") as z:
            models.append((z.read("policy.pth"), (out / "model_vecnormalize.pkl").read_bytes()))
    assert len(curves[0]) == 4 and curves[0] == curves[1]
    assert models[0] == models[1]


@pytest.mark.parametrize("scenario", ["wall_all_loops", "free_motion_internal"])
def test_lazy_twin_gives_the_eager_twins_rewards(scenario: str) -> None:
    """The fast path runs the counterfactual twin only at the first decision whose action can move the
    plant (gated wall channels: once contact is commanded; never without contact): observations,
    rewards, reward terms and flags equal the reference path's (twin at every reset) bit for bit under
    random actions on randomized plants, and the twin is never built in the scenario without contact."""
    cfg = ResidualEnvConfig(scenario=scenario, mismatch="randomized", base="cascade", setpoint_channels=("wall",),
                            reward_floor=(0.001, 0.01, 0.001), action_penalty=70.0)
    runs = []
    for fast in (True, False):
        env = CoopImpedanceResidualEnv(cfg, fast=fast)
        rng = np.random.default_rng(4)
        steps = []
        for episode in range(2):
            obs, _ = env.reset(seed=31 if episode == 0 else None)
            steps.append((obs, None))
            done = False
            while not done:
                obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                steps.append((obs, (reward, info["reward_terms"], term, trunc)))
                done = term or trunc
        if fast:
            assert (env._counterfactual.twin is None) == (scenario == "free_motion_internal")
        runs.append(steps)
    assert len(runs[0]) == len(runs[1]) > 40
    for (o1, r1), (o2, r2) in zip(*runs, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2
    if scenario == "wall_all_loops":  # the contact phase's terms are the twin's, not zero
        assert any(r[1]["contact_force"] != 0.0 for _, r in runs[0][1:])
