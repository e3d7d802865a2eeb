"""CoopImpedanceResidual-v0: a learner adds a residual to the cascade controller's torques.

Inside, the plant is :class:`coop_envs.env.CoopImpedanceEnv` at 1 kHz (with the plant of a
:mod:`coop_envs.agents.mismatch` config) and the cascade (:class:`coop_envs.baselines.cascade.CascadePolicy`, with its
own nominal models) supplies the **base action** at every physics step. The learner decides at
``decision_hz`` (default 50 Hz = 20 physics steps per decision); its action ``a`` in
``Box(-1, 1, (6N,), float32)`` is held until the next decision and added to the base at every
physics step as

- ``residual="joint_torque"`` (default): tau = torque_scale * a (N m per joint);
- ``residual="ee_wrench"``: a wrench per arm at its end-effector, world axes,
  w_i = [force_scale a_f,i (N); moment_scale a_mu,i (N m)], mapped to joint torques
  tau_i = J_i^T w_i with the controller's model Jacobian J_i at that physics step;

both divided by the torque limits into the inner env's normalised action. ``base="none"`` drops
the cascade (the from-scratch learner): the action is then the whole torque, torque_scale = the
torque limits. With ``a = 0`` the rollout is bit-identical to the cascade alone on the same plant.

Observation: see :func:`residual_observation_layout` (``env.obs_layout`` maps names to slices).
Reward per decision: the terms of :func:`coop_envs.task.reward_terms` (internal wrench, contact
force, pose; the effort term on the residual ``a``, named ``residual``) averaged over the
decision's physics steps, plus ``termination`` = -termination_penalty per decision left when the
inner env terminates; ``info["reward_terms"]`` holds them and the reward is their sum.
Termination and truncation are the inner env's.

The commanded object trajectory couples the commanded wall penetration to the commanded contact
force with the controller's wall model (T5.11 with S_env = ``CascadeConfig.environment``), not
with the plant's: the planner only knows the model, so a stiffer or softer plant wall shows up
as a contact-force error, as on a real set-up.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch, load_mismatch
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, load_controller_config
from coop_envs.baselines.fused import RESIDUAL_TERMS, FusedLoop
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from coop_envs import core
from coop_envs.config import from_dict, load_yaml, non_negative, positive
from coop_envs.env import DEFAULT_SCENARIO, CoopImpedanceEnv, ObservationLayout
from coop_envs.errors import ConfigError, InvalidActionError
from coop_envs.geometry import internal_wrench, orientation_error, quat_to_matrix
from coop_envs.params import SceneParams, load_scene
from coop_envs.scenarios import References, ScenarioConfig, ScenarioReference, load_scenario
from coop_envs.task import RewardWeights, TerminationLimits, reward_terms

Array = NDArray[np.float64]

OBS_CLIP = 10.0


def _observation_parts(n_arms: int) -> list[tuple[str, NDArray[np.float64]]]:
    """(name, per-entry scale) of every observation part, in order; units as in the layout's doc."""
    n6 = 6 * n_arms

    def per_arm(force: float, moment: float) -> NDArray[np.float64]:
        return np.tile([force] * 3 + [moment] * 3, n_arms)

    def const(value: float, size: int) -> NDArray[np.float64]:
        return np.full(size, value)

    return [
        ("pose_error", const(0.002, 3)),
        ("rotation_error", const(0.02, 3)),
        ("velocity_error", const(0.02, 3)),
        ("angular_velocity_error", const(0.2, 3)),
        ("internal_wrench_error", per_arm(1.0, 0.1)),
        ("contact_force_error", const(5.0, 1)),
        ("pose_error_integral", const(0.005, 3)),
        ("rotation_error_integral", const(0.01, 3)),
        ("internal_wrench_error_integral", per_arm(0.2, 0.02)),
        ("contact_force_error_integral", const(1.0, 1)),
        ("contact_force_command", const(5.0, 1)),
        ("phase", const(1.0, 1)),
        ("q", const(np.pi, n6)),
        ("qd", const(2.0, n6)),
        ("base_action", const(0.1, n6)),
        ("previous_residual", const(1.0, n6)),
    ]


# The parts integrated over the episode (sampled at the decisions), and what they integrate.
_INTEGRALS = {
    "pose_error_integral": "pose_error",
    "rotation_error_integral": "rotation_error",
    "internal_wrench_error_integral": "internal_wrench_error",
    "contact_force_error_integral": "contact_force_error",
}


def residual_observation_layout(n_arms: int) -> ObservationLayout:
    """The learner's observation, in order; world axes; every entry is its value divided by its
    scale, then clipped to [-10, 10]:

    ========================================  ======  ======================================
    part                                      size    value / scale
    ========================================  ======  ======================================
    ``pose_error``                            3       p_c - p_o / 2 mm
    ``rotation_error``                        3       e(R_o, R_c) / 0.02 rad
    ``velocity_error``                        3       v_c - v_o / 0.02 m/s
    ``angular_velocity_error``                3       w_c - w_o / 0.2 rad/s
    ``internal_wrench_error``                 6N      h_Id - h_I per arm / [1 N; 0.1 N m]
    ``contact_force_error``                   1       f_c - f (z, load cell) / 5 N
    ``pose_error_integral``                   3       integral of the pose error / 5 mm s
    ``rotation_error_integral``               3       / 0.01 rad s
    ``internal_wrench_error_integral``        6N      / [0.2 N s; 0.02 N m s]
    ``contact_force_error_integral``          1       / 1 N s
    ``contact_force_command``                 1       f_c / 5 N
    ``phase``                                 1       t / scenario duration
    ``q``, ``qd``                             6N, 6N  joint angles / pi rad, velocities / 2 rad/s
    ``base_action``                           6N      the cascade's next normalised action / 0.1
    ``previous_residual``                     6N      the last action, in [-1, 1]
    ========================================  ======  ======================================

    Measured quantities only: h_I is T3.43 on the measured wrenches with the measured
    (motion-capture) object pose and the nominal grasp points; the integrals are rectangle sums
    over the decisions since reset. ``base_action`` is zero for ``base="none"``.
    """
    slices: dict[str, slice] = {}
    start = 0
    for name, scale in _observation_parts(n_arms):
        slices[name] = slice(start, start + scale.size)
        start += scale.size
    return ObservationLayout(slices, start)


@dataclass(frozen=True)
class ResidualEnvConfig:
    """Configuration of CoopImpedanceResidual-v0 (see the module docstring); units SI.

    ``initial_offset_std`` [m, rad]: a seeded Gaussian initial object-pose offset per axis, added to
    the scenario's fixed one, so that episodes differ even on a fixed plant. ``reward``: a YAML
    ``reward:`` block replaces the whole default (missing keys take RewardWeights's own defaults).
    ``termination_penalty``: per decision left in the episode when the inner env terminates.
    """

    scenario: str = DEFAULT_SCENARIO
    controller: str | None = None  # controller config name or YAML (default: the scenario's)
    mismatch: str = "nominal"  # configs/mismatch/NAME.yaml or a path
    initial_offset_std: tuple[float, float] = (0.002, 0.01)  # [m], [rad]
    decision_hz: float = 50.0
    base: Literal["cascade", "none"] = "cascade"
    residual: Literal["ee_wrench", "joint_torque"] = "joint_torque"
    force_scale: float = 1.0  # [N] per unit action (ee_wrench)
    moment_scale: float = 0.1  # [N m] per unit action (ee_wrench)
    torque_scale: tuple[float, ...] = (0.5, 0.5, 0.5, 0.05, 0.02, 0.02)  # [N m] per unit, joints 1-6
    reward: RewardWeights = field(default_factory=lambda: RewardWeights(internal_wrench=3.0, pose=100.0, effort=1.0))
    termination_penalty: float = 10.0
    limits: TerminationLimits = field(default_factory=TerminationLimits)

    def __post_init__(self) -> None:
        positive("decision_hz", self.decision_hz)
        positive("force_scale", self.force_scale)
        positive("moment_scale", self.moment_scale)
        if len(self.initial_offset_std) != 2:
            raise ConfigError("initial_offset_std: expected [position m, rotation rad]")
        for v in self.initial_offset_std:
            non_negative("initial_offset_std", v)
        if len(self.torque_scale) != 6:
            raise ConfigError(f"torque_scale: expected 6 numbers (N m per joint), got {len(self.torque_scale)}")
        for v in self.torque_scale:
            positive("torque_scale", v)
        non_negative("termination_penalty", self.termination_penalty)
        if self.base == "none" and self.residual != "joint_torque":
            raise ConfigError("base 'none' (from scratch) needs residual 'joint_torque' (the whole torque)")


def as_env_config(value: ResidualEnvConfig | Mapping[str, Any] | str | Path | None) -> ResidualEnvConfig:
    """A :class:`ResidualEnvConfig` from an instance, a mapping, a YAML path or None (defaults)."""
    if value is None:
        return ResidualEnvConfig()
    if isinstance(value, ResidualEnvConfig):
        return value
    if isinstance(value, Mapping):
        return from_dict(ResidualEnvConfig, dict(value), "config")
    return load_yaml(ResidualEnvConfig, value)


def residual_scenario(config: ResidualEnvConfig) -> ScenarioConfig:
    """The config's scenario with ``initial_offset_std`` as its random initial-offset parts."""
    scenario = load_scenario(config.scenario)
    offset = dataclasses.replace(
        scenario.initial_offset,
        random_position_std=config.initial_offset_std[0],
        random_rotvec_std=config.initial_offset_std[1],
    )
    return dataclasses.replace(scenario, initial_offset=offset)


class CoopImpedanceResidualEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Residual learning on top of the cascade, on a (possibly mismatched) plant.

    Args:
        config: :class:`ResidualEnvConfig`, a mapping, a YAML path or None (defaults).
        mismatch: overrides ``config.mismatch``: a name, a YAML path or a :class:`MismatchConfig`.
        record: when True, ``info["trace"]`` holds the decision's per-physics-step series (for
            :mod:`coop_envs.agents.evaluate`).
        controller: overrides the base controller config (``config.controller``, else the scenario's).
        render_mode: None, ``"rgb_array"`` or ``"human"``: the plant env's, one frame per decision.
    """

    # render_fps: one frame per decision; each instance sets it from its decision rate.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": CoopImpedanceEnv.metadata["render_modes"], "render_fps": 50}

    def __init__(
        self,
        config: ResidualEnvConfig | Mapping[str, Any] | str | Path | None = None,
        mismatch: str | Path | MismatchConfig | None = None,
        record: bool = False,
        fast: bool = True,
        controller: CascadeConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            modes = self.metadata["render_modes"]
            raise ConfigError(f"render_mode: expected one of {modes} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = as_env_config(config)
        cfg = self.config
        source = cfg.mismatch if mismatch is None else mismatch
        self.mismatch: MismatchConfig = source if isinstance(source, MismatchConfig) else load_mismatch(source)
        self.record = record
        self.fast = fast
        self.scenario = residual_scenario(cfg)
        self.controller_config: CascadeConfig = (
            controller if controller is not None else load_controller_config(cfg.controller or self.scenario.controller)
        )
        self.nominal_scene: SceneParams = load_scene()
        n = self.nominal_scene.n_arms
        self.n_arms = n
        self.plant: PlantMismatch = self.mismatch.plant
        self.inner = self._make_inner(self.plant)
        self.dt = self.inner.dt
        self.steps_per_decision = round(1.0 / (cfg.decision_hz * self.dt))
        if self.steps_per_decision < 1 or abs(self.steps_per_decision * cfg.decision_hz * self.dt - 1.0) > 1e-9:
            raise ConfigError(
                f"decision_hz: expected a divisor of the physics rate {1 / self.dt:g} Hz, got {cfg.decision_hz}"
            )
        self.decisions_per_episode = round(self.scenario.duration * cfg.decision_hz)
        self.metadata = {**self.metadata, "render_fps": cfg.decision_hz}
        self._policy = CascadePolicy(self.controller_config, n) if cfg.base == "cascade" else None
        self._loop = FusedLoop(self._policy, self.controller_config, n, self.steps_per_decision) if fast else None
        self._limit = self.inner.action_scale
        self._torque_scale = np.tile(np.asarray(cfg.torque_scale), n) if cfg.base == "cascade" else self._limit
        self._wrench_scale = np.tile([cfg.force_scale] * 3 + [cfg.moment_scale] * 3, n)
        self._grasp_o = self.nominal_scene.grasp_points_object()
        self.obs_layout = residual_observation_layout(n)
        self._obs_scale = np.concatenate([scale for _, scale in _observation_parts(n)])
        self._integral = np.zeros(self.obs_layout.size)
        self._refs = References.allocate(n)  # the commanded references, for record=True
        self.action_space = spaces.Box(-1.0, 1.0, (6 * n,), np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.obs_layout.size,), np.float32)
        self._residual = np.zeros(6 * n)
        self._base = np.zeros(6 * n)
        self._inner_obs = np.zeros(self.inner.obs_layout.size, np.float32)
        self._decisions = 0
        self._needs_reset = True

    def _make_inner(self, plant: PlantMismatch) -> CoopImpedanceEnv:
        """The plant env for ``plant``: its scene, sensor model and motor gains; the commands (the
        commanded penetration and internal wrench) planned with the controller's wall model and the
        nominal grasp points."""
        env = CoopImpedanceEnv(
            scenario=self.scenario,
            scene=plant.scene(self.nominal_scene),
            sensor_noise=plant.plant_sensor_noise(),
            limits=self.config.limits,
            fast=self.fast,
            render_mode=self.render_mode,
        )
        self._apply_gear(env, plant)
        env.reference = ScenarioReference(
            env.scenario, self.nominal_scene.grasp_points_object(), self.controller_config.environment.stiffness
        )
        return env

    def _apply_gear(self, env: CoopImpedanceEnv, plant: PlantMismatch) -> None:
        """The plant's motor gains into ``env``'s MuJoCo model (actuator_gear[:, 0])."""
        gear = plant.motor_gear(self.n_arms)
        if gear is not None:
            env.physics.model.actuator_gear[:, 0] = gear

    @property
    def base_policy(self) -> CascadePolicy | None:
        """The cascade supplying the base action (None for ``base="none"``)."""
        return self._policy

    # --- Gymnasium API -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Draw the episode's plant (randomized mismatch) and reset the plant env and the cascade.

        The plant env is reset with ``seed`` when given, otherwise with a seed drawn from this
        env's generator, so that a seeded sequence of episodes is reproducible.
        """
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset options: expected none, got {sorted(options)}")
        plant = self.mismatch.draw(self.np_random, self.nominal_scene)
        if plant != self.plant:
            if self.fast:  # same MjModel, new parameters (no rebuild)
                self.inner.set_plant(plant.scene(self.nominal_scene), plant.plant_sensor_noise())
                self._apply_gear(self.inner, plant)
            else:
                self.inner.close()
                self.inner = self._make_inner(plant)
            self.plant = plant
        inner_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        obs, _ = self.inner.reset(seed=inner_seed)
        self._inner_obs = obs
        if self._policy is not None:
            self._policy.reset()
        self._base = self._base_action(obs)
        self._residual[:] = 0.0
        self._integral[:] = 0.0
        self._decisions = 0
        self._needs_reset = False
        return self._observe(integrate=False), {"plant": plant}

    def _base_action(self, obs: NDArray[np.float32]) -> Array:
        """The cascade's normalised action for ``obs``, exactly as CascadePolicy.act gives it."""
        if self._policy is None:
            return np.zeros(6 * self.n_arms)
        return self._policy.act(obs).astype(float)

    def _residual_action(self) -> Array:
        """The held residual as a normalised inner action, at the current physics step."""
        if self.config.residual == "joint_torque":
            return self._residual * self._torque_scale / self._limit
        assert self._policy is not None
        out = np.empty(6 * self.n_arms)
        core.jt_wrench_into(self._policy.controller.jacobians, self._residual * self._wrench_scale, self._limit, out)
        return out

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold ``action`` for one decision (``steps_per_decision`` physics steps).

        With ``fast=True`` the decision is one compiled call
        (:func:`coop_envs.baselines.fused.run_steps`); otherwise the Python loop of inner ``env.step``
        calls. Both give the same results bit for bit.
        """
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise InvalidActionError(f"action: expected finite values of shape {self.action_space.shape}, got {a!r}")
        self._residual[:] = np.clip(a, -1.0, 1.0)
        trace: dict[str, list[Any]] = {}
        if self._loop is not None and self._loop.available(self.inner):
            sums, terminated, truncated, info = self._loop.decision(self, trace)
        else:
            sums, terminated, truncated, info = self._python_decision(trace)
        self._decisions += 1
        decision_terms = {k: v / self.steps_per_decision for k, v in sums.items()}
        left = max(self.decisions_per_episode - self._decisions, 0)
        decision_terms["termination"] = -self.config.termination_penalty * left if terminated else 0.0
        reward = float(sum(decision_terms.values()))
        if terminated or truncated:
            self._needs_reset = True
        out = {
            "reward_terms": decision_terms,
            "internal_wrench": info["internal_wrench"],
            "contact_force": info["contact_force"],
            "position_error": info["position_error"],
            "rotation_error": info["rotation_error"],
            "diverged": info["diverged"],
            "termination_reason": self._termination_reason(info, terminated, truncated),
            "mujoco_warnings": info.get("mujoco_warnings", ()),
            "time": info["time"],
            "plant": self.plant,
        }
        if self.record:
            out["trace"] = {k: np.asarray(v, dtype=float) for k, v in trace.items()}
            out["trace"]["reward"][-1] += decision_terms["termination"]
        return self._observe(integrate=True), reward, bool(terminated), bool(truncated), out

    def _termination_reason(self, info: dict[str, Any], terminated: bool, truncated: bool) -> str:
        """The inner env's reason for the decision's last physics step (the fused loop's info has none)."""
        if "termination_reason" in info:
            return str(info["termination_reason"])
        if terminated:
            return self.inner._termination_reason(bool(info["diverged"]), info) or "limit"
        return "time_limit" if truncated else ""

    def _python_decision(self, trace: dict[str, list[Any]]) -> tuple[dict[str, float], bool, bool, dict[str, Any]]:
        """The decision as a Python loop of inner env steps: reward-term sums, terminated, truncated, last info."""
        weights = self.config.reward
        sums = dict.fromkeys(RESIDUAL_TERMS, 0.0)
        terminated = truncated = False
        info: dict[str, Any] = {}
        mujoco_warnings: list[str] = []
        for _ in range(self.steps_per_decision):
            obs, _, terminated, truncated, info = self.inner.step(self._base + self._residual_action())
            mujoco_warnings.extend(info["mujoco_warnings"])
            terms = reward_terms(
                weights,
                info["internal_wrench"],
                info["internal_wrench_desired"],
                info["contact_force"],
                info["contact_force_commanded"],
                info["position_error"],
                info["rotation_error"],
                self._residual,
            )
            terms["residual"] = terms.pop("effort")
            for k, v in terms.items():
                sums[k] += v
            if self.record:
                self._record(trace, info, sum(terms.values()) / self.steps_per_decision)
            self._inner_obs = obs
            if terminated or truncated:
                break
            self._base = self._base_action(obs)
        info = {**info, "mujoco_warnings": tuple(mujoco_warnings)}
        return sums, terminated, truncated, info

    def _record(self, trace: dict[str, list[Any]], info: dict[str, Any], reward: float) -> None:
        """Append one physics step to ``trace`` (the fields of coop_envs.baselines.evaluate.Rollout)."""
        ph, refs = self.inner.physics, self._refs
        self.inner.reference.evaluate(info["time"], refs)
        row = {
            "time": info["time"],
            "internal_wrench": info["internal_wrench"],
            "internal_wrench_desired": info["internal_wrench_desired"],
            "contact_force": info["contact_force"],
            "contact_force_commanded": info["contact_force_commanded"],
            "object_position_error": refs.p - ph.object_position(),
            "object_rotation_error": orientation_error(ph.object_rotation(), refs.R),
            "torque": info["torque"],
            "grasp_drift": [info["grasp_drift_position"], info["grasp_drift_rotation"]],
            "reward": reward,
            "clipped": info["action_clipped"],
        }
        for k, v in row.items():
            trace.setdefault(k, []).append(v)

    # --- observation ---------------------------------------------------------------------------
    def _errors(self) -> dict[str, Array]:
        """The tracking errors (SI units) at the current inner observation, by layout part name."""
        o = self._inner_obs.astype(float)
        lay = self.inner.obs_layout
        quat = lay.get(o, "object_quat")
        r_o = quat_to_matrix(quat / np.linalg.norm(quat))
        h_int = internal_wrench(lay.get(o, "wrench"), self._grasp_o @ r_o.T)
        f_err = lay.get(o, "ref_contact_force")[2:] - lay.get(o, "contact_force")[2:]
        return {
            "pose_error": lay.get(o, "ref_pos") - lay.get(o, "object_pos"),
            "rotation_error": orientation_error(r_o, lay.get(o, "ref_rot").reshape(3, 3)),
            "velocity_error": lay.get(o, "ref_vel") - lay.get(o, "object_vel"),
            "angular_velocity_error": lay.get(o, "ref_angvel") - lay.get(o, "object_angvel"),
            "internal_wrench_error": lay.get(o, "ref_internal_wrench") - h_int,
            "contact_force_error": f_err,
        }

    def _observe(self, integrate: bool) -> NDArray[np.float32]:
        """The learner's observation; ``integrate``: add this decision's errors to the integrals."""
        o = self._inner_obs.astype(float)
        lay = self.inner.obs_layout
        s = self.obs_layout.slices
        out = np.empty(self.obs_layout.size)
        errors = self._errors()
        for name, value in errors.items():
            out[s[name]] = value
        for name, source in _INTEGRALS.items():
            if integrate:
                self._integral[s[name]] += errors[source] / self.config.decision_hz
            out[s[name]] = self._integral[s[name]]
        out[s["contact_force_command"]] = lay.get(o, "ref_contact_force")[2]
        out[s["phase"]] = lay.get(o, "time")[0] / self.scenario.duration
        out[s["q"]] = lay.get(o, "q")
        out[s["qd"]] = lay.get(o, "qd")
        out[s["base_action"]] = self._base
        out[s["previous_residual"]] = self._residual
        return np.clip(out / self._obs_scale, -OBS_CLIP, OBS_CLIP).astype(np.float32)

    def render(self) -> NDArray[np.uint8] | None:
        """The plant env's frame (see :meth:`CoopImpedanceEnv.render`), rendered once per decision."""
        return self.inner.render()

    def close(self) -> None:
        """Close the plant env."""
        self.inner.close()
