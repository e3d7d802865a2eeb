"""CoopImpedance-v1: the Gymnasium environment (physics + scenario task + observation/reward).

Action: normalised actuator commands in [-1, 1]^(6N), scaled by ``SceneParams.action_scale()``
(the joint torque limits of each Philips arm, or the force/moment limits of an ideal EE); values
outside [-1, 1] are clipped (the count is ``info["action_clipped"]``); NaN/inf or a wrong shape
raise ``ValueError`` and leave the simulation untouched.

Observation: a flat float32 vector; ``env.unwrapped.obs_layout`` maps names to slices (see
:func:`observation_layout` for the names, units and frames). It holds what a real set-up measures
(joint encoders, wrist force/torque sensors, motion capture of the object, the wall's load cell)
and the task's current commands; nothing privileged.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from coop_envs import core, gl, mjwarnings
from coop_envs.arm_model import ArmModel, scene_arm_models
from coop_envs.config import from_dict, load_yaml, replace_nested
from coop_envs.errors import ConfigError, InvalidActionError, RenderingError
from coop_envs.geometry import (
    grasp_matrix,
    grasp_pinv,
    internal_wrench,
    matrix_to_quat,
    quat_to_matrix,
    rotvec_to_matrix,
)
from coop_envs.kinematics import grasp_frames, seed_for, solve_ik
from coop_envs.mjcall import mj_step_address
from coop_envs.params import URDF_ARMS, SceneParams, check_episode_steps, load_scene
from coop_envs.physics import CoopPhysics
from coop_envs.robots import joint_count, layout_overrides
from coop_envs.scenarios import References, ScenarioConfig, ScenarioReference, load_scenario
from coop_envs.task import (
    REWARD_TERMS,
    RewardWeights,
    SensorNoise,
    TerminationLimits,
    damage,
    pose_errors,
    reward_terms,
)

Array = NDArray[np.float64]

DEFAULT_SCENARIO = "wall_all_loops"
# The observation parts a real set-up measures (delayed by SensorNoise.delay_steps); the rest are commands.
MEASURED_PARTS = ("q", "qd", "ee_pos", "ee_quat", "ee_twist", "wrench", "object_pos", "object_quat", "object_vel",
                  "object_angvel", "contact_force")


@dataclass(frozen=True)
class ObservationLayout:
    """Names of the observation's parts and their slices; ``get(obs, name)`` reads one."""

    slices: Mapping[str, slice]
    size: int

    def get(self, obs: NDArray[Any], name: str) -> NDArray[Any]:
        """The part ``name`` of ``obs`` (works on a batch of observations, last axis)."""
        return obs[..., self.slices[name]]


def observation_layout(n_arms: int, arm_model: str) -> ObservationLayout:
    """The observation's parts, in order (world axes throughout):

    Philips and URDF arms: ``q`` (nj N, rad), ``qd`` (nj N, rad/s), nj joints per arm (Panda 7, else 6).
    Ideal arms: ``ee_pos`` (3N, m), ``ee_quat``
    (4N, [w x y z]), ``ee_twist`` (6N, [m/s; rad/s]). Then for all: ``wrench`` (6N, measured h_i,
    EE on object at the grasp, [N; N m]), ``object_pos`` (3, m), ``object_quat`` (4), ``object_vel``
    (3, m/s), ``object_angvel`` (3, rad/s), ``contact_force`` (3, N, object on wall: load cell),
    ``ref_pos`` (3, m), ``ref_rot`` (9, commanded rotation matrix, row-major), ``ref_vel`` (3),
    ``ref_angvel`` (3), ``ref_acc`` (3, m/s^2), ``ref_angacc`` (3, rad/s^2), ``ref_internal_wrench``
    (6N, desired h_I, N, N m), ``ref_contact_force`` (3, N), ``time`` (1, s).
    """
    parts: list[tuple[str, int]]
    if arm_model != "ideal":
        nj = joint_count(arm_model)
        parts = [("q", nj * n_arms), ("qd", nj * n_arms)]
    else:
        parts = [("ee_pos", 3 * n_arms), ("ee_quat", 4 * n_arms), ("ee_twist", 6 * n_arms)]
    parts += [
        ("wrench", 6 * n_arms),
        ("object_pos", 3),
        ("object_quat", 4),
        ("object_vel", 3),
        ("object_angvel", 3),
        ("contact_force", 3),
        ("ref_pos", 3),
        ("ref_rot", 9),
        ("ref_vel", 3),
        ("ref_angvel", 3),
        ("ref_acc", 3),
        ("ref_angacc", 3),
        ("ref_internal_wrench", 6 * n_arms),
        ("ref_contact_force", 3),
        ("time", 1),
    ]
    slices: dict[str, slice] = {}
    start = 0
    for name, n in parts:
        slices[name] = slice(start, start + n)
        start += n
    return ObservationLayout(slices, start)


ACTION_KINDS = "fiu"  # NumPy kinds of an action: float, signed and unsigned integer


def as_action(action: Any, shape: tuple[int, ...]) -> Array:
    """``action`` as a float64 array of ``shape`` with finite entries; raises InvalidActionError otherwise,
    for complex and boolean arrays too (NumPy would drop an imaginary part or read True as 1)."""
    try:
        raw = np.asarray(action)
    except (TypeError, ValueError) as exc:  # e.g. a ragged sequence
        raise InvalidActionError(f"action: expected a numeric array of shape {shape}, got {type(action).__name__}"
                                 ) from exc
    if raw.dtype.kind not in ACTION_KINDS:
        raise InvalidActionError(f"action: expected real numbers (float or integer) of shape {shape}, got dtype "
                                 f"{raw.dtype} ({type(action).__name__})")
    if raw.shape != shape:
        raise InvalidActionError(f"action: expected shape {shape}, got {raw.shape}")
    a = raw.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InvalidActionError(f"action: expected finite values, got {a[bad].tolist()} at entries {bad.tolist()}")
    return a


def _as_config(cls: type, value: Any, name: str) -> Any:
    """A config dataclass from an instance, a mapping, a YAML path or None (defaults)."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        return from_dict(cls, dict(value), name)
    if isinstance(value, str | Path):
        return load_yaml(cls, value)
    raise ConfigError(f"{name}: expected {cls.__name__}, a mapping or a YAML path, got {type(value).__name__}")


def _check_argument_types(scene_overrides: Any, n_arms: Any, arm_model: Any) -> None:
    """Raise ConfigError for constructor arguments of the wrong type (before they are merged)."""
    if scene_overrides is not None and not isinstance(scene_overrides, Mapping):
        raise ConfigError(f"scene_overrides: expected a mapping or None, got {type(scene_overrides).__name__}")
    if n_arms is not None and (isinstance(n_arms, bool) or not isinstance(n_arms, int | np.integer)):
        raise ConfigError(f"n_arms: expected an integer or None, got {n_arms!r}")
    if arm_model is not None and not isinstance(arm_model, str):
        raise ConfigError(f"arm_model: expected a name or None, got {arm_model!r}")


class CoopImpedanceEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """N arms holding a sphere against a compliant wall, tracking the scenario's commands.

    Args:
        scenario: scenario name (``coop-envs scenarios`` lists them) or path to a scenario YAML.
        render_mode: None, ``"rgb_array"`` (offscreen) or ``"human"`` (passive MuJoCo viewer).
        reward_weights, sensor_noise, limits: :class:`RewardWeights`, :class:`SensorNoise`,
            :class:`TerminationLimits`, as instances, mappings or YAML paths.
        scene: :class:`SceneParams`, a YAML path, or None (configs/scene/default.yaml).
        scene_overrides: nested mapping of scene fields to replace, e.g. ``{"object": {"mass": 0.5}}``.
        n_arms, arm_model: shortcuts for the scene fields of the same names (``"philips"``, ``"ideal"``,
            ``"panda"``, ``"ur5"``; a URDF arm also takes its default base layout, coop_envs.robots).
        width, height: rendered image size (pixels).
        all_internal_wrench_definitions: also report definitions 2 (De Pascali, R29) and 3 (Erhart &
            Hirche, R26/R27) of the internal wrench in ``info`` (see :meth:`internal_wrench_definitions`).
        rest_reset: reset into the rest state of the soft welds (:meth:`CoopPhysics.settle`: the held
            object does not accelerate at t = 0); False: the v0 reset (unstrained welds under the holding
            torques, which accelerate the object at t = 0).
        same_instant_ee: ideal arms' EE pose and twist in the observation of qpos/qvel's instant, the
            object's; False: the v0 observation (EE pose of the previous mj_forward, one step older).
    """

    # render_fps: one frame per env step (1 ms by default), so gymnasium's RecordVideo writes real time;
    # each instance sets it from its own timestep.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 1000}

    def __init__(
        self,
        scenario: str | Path = DEFAULT_SCENARIO,
        render_mode: str | None = None,
        reward_weights: RewardWeights | Mapping[str, float] | str | None = None,
        sensor_noise: SensorNoise | Mapping[str, Any] | str | None = None,
        limits: TerminationLimits | Mapping[str, float] | str | None = None,
        scene: SceneParams | str | Path | None = None,
        scene_overrides: Mapping[str, Any] | None = None,
        n_arms: int | None = None,
        arm_model: str | None = None,
        width: int = 640,
        height: int = 480,
        all_internal_wrench_definitions: bool = False,
        fast: bool = True,
        rest_reset: bool = True,
        same_instant_ee: bool = True,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            modes = self.metadata["render_modes"]
            raise ConfigError(f"render_mode: expected one of {modes} or None, got {render_mode!r}")
        _check_argument_types(scene_overrides, n_arms, arm_model)
        self.render_mode = render_mode
        params = scene if isinstance(scene, SceneParams) else load_scene(scene)
        overrides = dict(scene_overrides or {})
        if n_arms is not None:
            overrides["n_arms"] = n_arms
        if arm_model is not None:
            overrides["arm_model"] = arm_model
        if overrides.get("arm_model") in URDF_ARMS and "base_positions" not in overrides:
            n_layout = int(overrides.get("n_arms", params.n_arms))
            overrides = layout_overrides(overrides["arm_model"], n_layout) | overrides
        if "n_arms" in overrides and "grasp_directions" not in overrides:
            overrides["grasp_directions"] = _ring_directions(int(overrides["n_arms"]))
            if params.arm_model == "philips" and overrides.get("arm_model", params.arm_model) == "philips":
                overrides.setdefault("base_positions", _ring_bases(int(overrides["n_arms"])))
        self.scene: SceneParams = replace_nested(params, overrides, "scene_overrides")
        self.reward_weights: RewardWeights = _as_config(RewardWeights, reward_weights, "reward_weights")
        self.sensor_noise: SensorNoise = _as_config(SensorNoise, sensor_noise, "sensor_noise")
        self.limits: TerminationLimits = _as_config(TerminationLimits, limits, "limits")
        self.width, self.height = width, height
        self.all_internal_wrench_definitions = all_internal_wrench_definitions
        self.fast = fast
        self.rest_reset = rest_reset
        self.same_instant_ee = same_instant_ee

        n = self.scene.n_arms
        self.n_arms = n
        self._set_scenario(scenario)
        p0 = np.array(self.scenario.initial_pose.position)
        self.physics = CoopPhysics(self.scene, p0, rotvec_to_matrix(np.array(self.scenario.initial_pose.rotvec)))
        self._ik_arms = self._make_ik_arms(self.scene)
        self.obs_layout = observation_layout(n, self.scene.arm_model)
        self.action_scale = self.scene.action_scale()
        self.action_space = spaces.Box(-1.0, 1.0, self.action_scale.shape, np.float32)
        # Bounds: the whole finite float32 range (Gymnasium's checker rejects infinite bounds).
        big = float(np.finfo(np.float32).max)
        self.observation_space = spaces.Box(-big, big, (self.obs_layout.size,), np.float32)
        self.dt = self.scene.timestep
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self._check_image_size()
        mjwarnings.install()
        if render_mode == "human" and not gl.has_display():
            warnings.warn(
                "render_mode='human': no display (DISPLAY / WAYLAND_DISPLAY unset); frames are rendered "
                "offscreen and not shown",
                stacklevel=2,
            )
        self._refs = References.allocate(n)
        self._h_int_sensors = np.zeros(6 * n)  # desired internal wrench at the sensors' instant
        self._obs = np.zeros(self.obs_layout.size)
        self._measured = np.concatenate(
            [np.arange(sl.start, sl.stop) for name, sl in self.obs_layout.slices.items() if name in MEASURED_PARTS]
        )
        self._delay_buffer = np.zeros((self.sensor_noise.delay_steps, self._measured.size))
        self._delay_pos = 0
        self._bias = np.zeros(6 * n)
        self._grasp_o = self.scene.grasp_points_object()
        self._build_core()
        self._steps = 0
        self._max_steps = 0
        self._needs_reset = True
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None

    @staticmethod
    def _make_ik_arms(scene: SceneParams) -> list[ArmModel]:
        """The plant's true arm kinematics (Pinocchio), used only to place the arms at their grasps at reset."""
        return scene_arm_models(scene) if scene.arm_model != "ideal" else []

    # --- the compiled core (fast path) ---------------------------------------------------------
    def _build_core(self) -> None:
        """Pack the physics, task and noise settings for :mod:`coop_envs.core` and allocate its buffers."""
        n, ph, noise = self.n_arms, self.physics, self.sensor_noise
        self._views = ph.views()
        self._backup = ph.backups()
        self._ii = core.pack_ints(ph, self.obs_layout.slices, self.same_instant_ee)
        std = np.tile(np.array([noise.force_std] * 3 + [noise.torque_std] * 3), n)
        self._white_noise = bool(noise.force_std > 0 or noise.torque_std > 0)
        self._mocap_noise = bool(noise.mocap_position_std > 0 or noise.mocap_rotation_std > 0)
        self._pp = core.pack_floats(self.scene.wall, self.scene.object.radius, self.limits, self.reward_weights,
                                    self.action_scale, self._bias, std)
        nu = self.action_scale.size
        self._bias_slot = slice(core.P_ARRAYS + nu, core.P_ARRAYS + nu + 6 * n)
        self._obs32 = np.zeros(self.obs_layout.size, np.float32)
        self._act = np.zeros(nu)
        self._h = np.zeros(6 * n)
        self._noise = np.zeros(6 * n)
        self._info_buf = np.zeros(core.K_VECTORS + 12 * n + 6 + nu)
        self._work = (np.zeros((n, 3)), np.zeros((6, 8)))  # core.step_info's scratch
        self._table = np.zeros((1, 34 + 6 * n))
        self._row = 0

    def set_plant(self, scene: SceneParams, sensor_noise: SensorNoise | None = None) -> None:
        """Switch to another plant of the same structure without rebuilding the env (e.g. a mismatch drawn
        per episode): ``scene``'s MuJoCo model is copied into the existing one
        (:meth:`CoopPhysics.set_scene`), the sensor model replaced; takes effect at the next reset.
        The result is the same env as one constructed with this scene and sensor noise.
        """
        p0 = np.array(self.scenario.initial_pose.position)
        self.physics.set_scene(scene, p0, rotvec_to_matrix(np.array(self.scenario.initial_pose.rotvec)))
        if scene.arm != self.scene.arm or scene.base_positions != self.scene.base_positions:
            self._ik_arms = self._make_ik_arms(scene)
        self.scene = scene
        self.sensor_noise = _as_config(SensorNoise, sensor_noise, "sensor_noise")
        self._delay_buffer = np.zeros((self.sensor_noise.delay_steps, self._measured.size))
        self.action_scale = scene.action_scale()
        self._grasp_o = scene.grasp_points_object()
        self._build_core()
        self._needs_reset = True

    # --- pickling --------------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """The env's state without its renderer and viewer (OpenGL contexts do not pickle)."""
        return self.__dict__ | {"_renderer": None, "_viewer": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore, re-pointing the compiled core at the copy's own MjData (views do not survive pickling)."""
        self.__dict__.update(state)
        self._views = self.physics.views()
        self._backup = self.physics.backups()
        # The reference table is shared read-only (ScenarioReference.table); a copy comes back writeable, a
        # different Numba type that would compile the core a second time.
        self._table.setflags(write=False)

    # --- scenario ------------------------------------------------------------------------------
    def _set_scenario(self, scenario: str | Path | ScenarioConfig) -> None:
        if not isinstance(scenario, str | Path | ScenarioConfig):
            raise ConfigError(f"scenario: expected a name, a YAML path or a ScenarioConfig, got {scenario!r}")
        cfg = scenario if isinstance(scenario, ScenarioConfig) else load_scenario(scenario)
        check_episode_steps(cfg.duration, self.scene.timestep, cfg.name)
        self.scenario = cfg
        self.reference = ScenarioReference(cfg, self.scene.grasp_points_object(), self.scene.wall.stiffness)

    @property
    def references(self) -> References:
        """The scenario's references at the current time (read-only use; refilled every step)."""
        if self.fast:
            row, n = self._table[self._row], self.n_arms
            h = core.T_H + 6 * n
            active = self.reference.contact_active(self.physics.time)
            return References(row[0:3], row[3:12].reshape(3, 3), row[12:15], row[15:18], row[18:21], row[21:24],
                              row[24:h], row[h:h + 3], row[h + 3:h + 9], active)
        return self._refs

    def torques_to_action(self, command: Array) -> NDArray[np.float32]:
        """Physical actuator commands (N m, or N / N m for ideal EEs) to normalised actions."""
        return (np.asarray(command, dtype=float) / self.action_scale).astype(np.float32)

    def action_to_torques(self, action: Array) -> Array:
        """Normalised actions (clipped to [-1, 1]) to physical actuator commands."""
        return np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.action_scale

    # --- Gymnasium API -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset to the grasp configuration at the scenario's initial object pose.

        ``options={"scenario": NAME}`` switches scenario. The actual object pose is the commanded
        one plus the scenario's initial offset (fixed part plus seeded random part); the arms are
        put on their grasps by IK (elbow-down), velocities zero, and held in static equilibrium
        (:meth:`CoopPhysics.hold_static`: the object's weight shared through G^+). With ``rest_reset``
        (default) the welds are then settled into their rest deformation (:meth:`CoopPhysics.settle`),
        so nothing accelerates at t = 0; without it (v0) they start unstrained.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        if "scenario" in options:
            self._set_scenario(options.pop("scenario"))
        if options:
            raise ValueError(f"reset options: expected only 'scenario', got {sorted(options)}")
        rng = self.np_random
        self.reference.evaluate(0.0, self._refs)
        dp, drv = self.reference.initial_offset(rng)
        p_o = self._refs.p + dp
        r_o = rotvec_to_matrix(drv) @ self._refs.R
        frames = grasp_frames(self.scene, p_o, r_o)
        ph = self.physics
        ph.reset()
        mjwarnings.take()  # drop warnings of the previous episode
        if self.scene.arm_model != "ideal":
            q = np.array(
                [
                    solve_ik(arm, p, r, seed_for(self.scene.base_positions[i], self.scene.arm_model))
                    for i, (arm, (p, r)) in enumerate(zip(self._ik_arms, frames, strict=True))
                ]
            )
            ph.set_state(q, p_o, matrix_to_quat(r_o))
        else:
            ph.set_state(None, p_o, matrix_to_quat(r_o))
            ph.set_ideal_ee_poses(np.array([f[0] for f in frames]), np.array([matrix_to_quat(f[1]) for f in frames]))
        # Static equilibrium: the object's weight shared through G^+ (no internal wrench), so the
        # first observation is the state the episode starts from, not one of unactuated arms.
        weight = np.zeros(6)
        weight[:3] = self.scene.object.mass * np.asarray(self.scene.gravity)
        hold = -(grasp_pinv(grasp_matrix(ph.grasp_points() - p_o)) @ weight).reshape(self.n_arms, 6)
        if self.rest_reset:
            ph.settle(hold)  # the welds' rest deformation: no acceleration at t = 0
        else:
            ph.hold_static(hold)
        noise = self.sensor_noise
        self._bias[:] = np.tile(np.concatenate([noise.force_bias, noise.torque_bias]), self.n_arms)
        if noise.random_bias_std > 0:
            self._bias += rng.normal(0.0, noise.random_bias_std, self._bias.shape)
        self._steps = 0
        self._max_steps = round(self.scenario.duration / self.dt)
        self._needs_reset = False
        if self.fast:
            self._pp[self._bias_slot] = self._bias
            self._table = self.reference.table(ph.time, float(ph.model.opt.timestep), self._max_steps + 1)
            self._row = 0
            self._act[:] = 0.0
            self._draw_noise()
            self._post(False, 0, 0)
            self._mocap()
            if noise.delay_steps:
                self._delay_measured(self._obs32)
            return self._obs32.copy(), self._reset_info(self._info_fast(0, False))
        h = self.physics.ee_wrenches().ravel().copy()
        f_ext = self.physics.wall_force()
        obs = self._observe(h, f_ext)
        self._h_int_sensors[:] = self._refs.h_int
        return obs, self._reset_info(self._info(np.zeros(self.action_space.shape), 0, False, h, f_ext))

    @staticmethod
    def _reset_info(info: dict[str, Any]) -> dict[str, Any]:
        """``reset``'s info: ``step``'s keys, the episode not ending (``termination_reason`` "") and the
        MuJoCo warnings raised while placing the arms."""
        info["termination_reason"] = ""
        info["mujoco_warnings"] = mjwarnings.take()
        return info

    def _validate_action(self, action: Any) -> Array:
        return as_action(action, self.action_space.shape)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Apply the action for one physics step (1 ms) and return obs, reward, terminated, truncated, info."""
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        if self.fast:
            return self._step_fast(action)
        a = self._validate_action(action)
        clipped = int(np.count_nonzero(np.abs(a) > 1.0))
        a = np.clip(a, -1.0, 1.0)
        # self._refs holds the references at the current time (filled by the last _observe). After the
        # step the sensors are still of this instant: keep its desired internal wrench to pair with them
        # (a diverged step is restored with mj_forward, and the refs are then re-evaluated at this instant).
        self._h_int_sensors[:] = self._refs.h_int
        diverged = self.physics.step(a * self.action_scale, self._refs.disturbance)
        self._steps += 1
        h = self.physics.ee_wrenches().ravel().copy()  # simulated (noise-free) h_i, stacked
        f_ext = self.physics.wall_force()  # object on wall (N, world), read once per step
        obs = self._observe(h, f_ext)
        info = self._info(a, clipped, diverged, h, f_ext)
        reward = float(sum(info["reward_terms"].values()))
        reason = self._termination_reason(diverged, info)
        terminated = bool(reason)
        truncated = not terminated and self._steps >= self._max_steps
        info["termination_reason"] = "time_limit" if truncated else reason
        info["mujoco_warnings"] = mjwarnings.take()
        if terminated or truncated:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(terminated), bool(truncated), info

    def _step_fast(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """``step`` through the compiled core: the same results as the reference path, bit for bit."""
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):
            a = self._validate_action(action)  # raises with the reference path's message
        if a.dtype.kind not in ACTION_KINDS or a.shape != self.action_space.shape:
            self._validate_action(action)
        if a.dtype != np.float64:
            a = a.astype(np.float64)
        ph = self.physics
        t = ph.data.time
        addr = mj_step_address()
        if addr is not None and not self._white_noise:  # pre-step, mj_step and post-step in one compiled call
            clipped, code = core.step_once(addr, ph.model._address, ph.data._address, a, self._ii, self._pp,
                                           self._views, self._backup, self._table, self._row, self._noise, False,
                                           self._h, self._obs32, self._act, self._info_buf, self._work)
            if clipped < 0:
                self._validate_action(action)
        else:  # the same steps, with the white noise drawn after the action is validated
            clipped = core.pre_step(a, self._ii, self._pp, self._views, self._table, self._row, self._act,
                                    self._backup)
            if clipped < 0:
                self._validate_action(action)
            mujoco.mj_step(ph.model, ph.data)
            self._draw_noise()
            code = self._post(True, self._row + 1, self._row)  # sensors still at the previous instant
        self._steps += 1
        diverged = code == 1
        if diverged:
            ph.restore(t)  # mj_forward: everything at the restored instant
            code = self._post(False, self._row, self._row)
        else:
            self._row += 1
        self._mocap()
        if self.sensor_noise.delay_steps:
            self._delay_measured(self._obs32)
        terminated = diverged or code == 2
        truncated = not terminated and self._steps >= self._max_steps
        if terminated or truncated:
            self._needs_reset = True
        info = self._info_fast(clipped, diverged)
        info["termination_reason"] = (
            (self._termination_reason(diverged, info) or "limit") if terminated else ("time_limit" if truncated else "")
        )
        info["mujoco_warnings"] = mjwarnings.take()
        if self.render_mode == "human":
            self.render()
        return self._obs32.copy(), self._reward, bool(terminated), bool(truncated), info

    def _termination_reason(self, diverged: bool, info: dict[str, Any]) -> str:
        """Why the episode terminates at this step, "" if it goes on: the first limit crossed, in the
        order of the termination rule (diverged, damage, position_error, rotation_error)."""
        if diverged:
            return "diverged"
        if damage(self.limits, info["internal_wrench"]):
            return "damage"
        if info["position_error"] > self.limits.max_position_error:
            return "position_error"
        if info["rotation_error"] > self.limits.max_rotation_error:
            return "rotation_error"
        return ""

    def _draw_noise(self) -> None:
        """The wrench sensors' white noise of this observation (standard normal, the reference's draw)."""
        if self._white_noise:
            self._noise[:] = self.np_random.normal(0.0, 1.0, self._noise.shape)

    def _post(self, check: bool, row: int, row_d: int) -> int:
        """:func:`coop_envs.core.post_step` on this env's buffers at reference rows ``row`` (state) and
        ``row_d`` (sensors)."""
        return int(core.post_step(self._ii, self._pp, self._views, self._backup, self._table, row, row_d,
                                  self.physics.data.time, check, self._noise, self._white_noise, self._h,
                                  self._obs32, self._act, self._info_buf, self._work))

    def _mocap(self) -> None:
        """Motion-capture noise on the observed object pose (drawn after the wrench noise, as the reference)."""
        if self._mocap_noise:
            ph, rng, noise = self.physics, self.np_random, self.sensor_noise
            lay = self.obs_layout.slices
            pos = ph.object_position() + rng.normal(0.0, noise.mocap_position_std, 3)
            rot = rotvec_to_matrix(rng.normal(0.0, noise.mocap_rotation_std, 3)) @ quat_to_matrix(ph.object_quat())
            self._obs32[lay["object_pos"]] = pos
            self._obs32[lay["object_quat"]] = matrix_to_quat(rot)

    def _info_fast(self, clipped: int, diverged: bool) -> dict[str, Any]:
        """The info dict of the reference path (same keys and values) from the core's info buffer."""
        b = self._info_buf.copy()  # the dict's arrays are views into this private copy
        v = b[:core.K_VECTORS].tolist()
        n6 = 6 * self.n_arms
        k = core.K_VECTORS
        self._reward = v[core.K_REWARD]
        info = {
            "reward_terms": dict(zip(REWARD_TERMS, v[core.K_TERMS:core.K_TERMS + 4], strict=True)),
            "internal_wrench": b[k:k + n6],
            "internal_wrench_desired": b[k + n6:k + 2 * n6],
            "contact_force": b[k + 2 * n6 + 3:k + 2 * n6 + 6],
            "contact_force_commanded": b[k + 2 * n6:k + 2 * n6 + 3],
            "position_error": v[core.K_POS_ERR],
            "rotation_error": v[core.K_ROT_ERR],
            "grasp_drift_position": v[core.K_DRIFT_POS],
            "grasp_drift_rotation": v[core.K_DRIFT_ROT],
            "torque": b[k + 2 * n6 + 6:],
            "action_clipped": clipped,
            "diverged": diverged,
            "time": self.physics.time,
        }
        if self.all_internal_wrench_definitions:
            info["internal_wrench_definitions"] = self.internal_wrench_definitions(info["torque"])
        return info

    # --- observation and info ------------------------------------------------------------------
    def _observe(self, h: Array, f_ext: Array) -> NDArray[np.float32]:
        ph, refs, lay, obs = self.physics, self._refs, self.obs_layout.slices, self._obs
        rng = self.np_random
        noise = self.sensor_noise
        self.reference.evaluate(ph.time, refs)
        if ph.ideal:
            d = ph.data
            for i, b in enumerate(ph.ee_bodies):
                jnt = ph.model.body_jntadr[b]
                v = d.qvel[ph.model.jnt_dofadr[jnt] : ph.model.jnt_dofadr[jnt] + 6]
                if self.same_instant_ee:  # qpos's instant, as the object's pose and twist
                    adr = ph.model.jnt_qposadr[jnt]
                    pos, quat = d.qpos[adr : adr + 3], d.qpos[adr + 3 : adr + 7]
                    rot = np.array(core.quat_to_rot(quat)).reshape(3, 3)
                else:  # v0: the pose of the last mj_forward (one step older than qpos after mj_step)
                    pos, quat, rot = d.xpos[b], d.xquat[b], d.xmat[b].reshape(3, 3)
                obs[lay["ee_pos"]][3 * i : 3 * i + 3] = pos
                obs[lay["ee_quat"]][4 * i : 4 * i + 4] = quat
                obs[lay["ee_twist"]][6 * i : 6 * i + 3] = v[:3]
                obs[lay["ee_twist"]][6 * i + 3 : 6 * i + 6] = rot @ v[3:]
        else:
            obs[lay["q"]] = ph.arm_q().ravel()
            obs[lay["qd"]] = ph.arm_qd().ravel()
        wrench = h + self._bias
        if noise.force_std > 0 or noise.torque_std > 0:
            std = np.tile(np.array([noise.force_std] * 3 + [noise.torque_std] * 3), self.n_arms)
            wrench = wrench + rng.normal(0.0, 1.0, wrench.shape) * std
        obs[lay["wrench"]] = wrench
        pos, quat = ph.object_position(), ph.object_quat()
        if noise.mocap_position_std > 0 or noise.mocap_rotation_std > 0:
            pos = pos + rng.normal(0.0, noise.mocap_position_std, 3)
            rot = rotvec_to_matrix(rng.normal(0.0, noise.mocap_rotation_std, 3)) @ quat_to_matrix(quat)
            quat = matrix_to_quat(rot)
        obs[lay["object_pos"]] = pos
        obs[lay["object_quat"]] = quat
        twist = ph.object_twist()
        obs[lay["object_vel"]] = twist[:3]
        obs[lay["object_angvel"]] = twist[3:]
        obs[lay["contact_force"]] = f_ext
        obs[lay["ref_pos"]] = refs.p
        obs[lay["ref_rot"]] = refs.R.ravel()
        obs[lay["ref_vel"]] = refs.v
        obs[lay["ref_angvel"]] = refs.w
        obs[lay["ref_acc"]] = refs.a
        obs[lay["ref_angacc"]] = refs.dw
        obs[lay["ref_internal_wrench"]] = refs.h_int
        obs[lay["ref_contact_force"]] = refs.f_contact
        obs[lay["time"]] = ph.time
        if self.sensor_noise.delay_steps:
            self._delay_measured(obs)
        return obs.astype(np.float32)

    def _delay_measured(self, obs: NDArray[Any]) -> None:
        """Replace the measured parts of ``obs`` by those of ``delay_steps`` observations ago (in place).

        A ring buffer of the last ``delay_steps`` measured vectors; at reset (step 0) it is filled
        with the current one, so the first observations repeat the reset state.
        """
        current = obs[self._measured]
        buf = self._delay_buffer
        if self._steps == 0:
            buf[:] = current
            self._delay_pos = 0
        k = self._delay_pos
        obs[self._measured] = buf[k]
        buf[k] = current
        self._delay_pos = (k + 1) % len(buf)

    def true_internal_wrench(self, h: Array | None = None) -> Array:
        """h_I = (I - G^+ G) h (T3.43) on the simulated (noise-free) wrenches h (default: read now)
        and the true grasp geometry of the same instant (site and body positions, not qpos)."""
        ph = self.physics
        h = ph.ee_wrenches().ravel() if h is None else h
        out = np.empty(6 * self.n_arms)
        r = ph.grasp_points() - ph.object_position_at_sensors()  # the sensors' instant (t_k after a step)
        core.internal_wrench_into(np.asarray(h, dtype=float), r, self._work[1], out)
        return out

    def internal_wrench_definitions(self, command: Array) -> dict[str, Array]:
        """The three internal-wrench definitions of controllers.md §4 on the true state, (6N,) each.

        ``command``: the physical actuator command of the last step. Definitions 2 and 3 need each
        EE's inertia M_i and the total wrench h^Sigma_i applied to it other than the grasp: for ideal
        EEs M_i = diag(m I, j I) and h^Sigma_i = command_i + m_i g; for Philips arms the task-space
        inertia Lambda_i = (J M^-1 J^T)^-1 of the plant and h^Sigma_i = J^-T (tau_i - C qd - g) +
        Lambda_i J_dot qd (so that Lambda_i xdd_i = h^Sigma_i - h_i).
        """
        from coop_envs.allocator import internal_wrench_gauss, internal_wrench_reduced

        ph, n, sc = self.physics, self.n_arms, self.scene
        p, p_o = ph.grasp_points().copy(), ph.object_position_at_sensors().copy()
        w_o = ph.object_twist()[3:]
        m_blocks = np.zeros((n, 6, 6))
        h_sum = np.zeros((n, 6))
        if ph.ideal:
            m_blocks[:] = np.diag([sc.ideal_ee_mass] * 3 + [sc.ideal_ee_inertia] * 3)
            h_sum[:] = command.reshape(n, 6)
            h_sum[:, :3] += sc.ideal_ee_mass * np.asarray(sc.gravity)
        else:
            q, qd = ph.arm_q(), ph.arm_qd()
            nj = q.shape[1]
            for i, arm in enumerate(self._ik_arms):
                arm.update(q[i], qd[i])
                lam = np.linalg.inv(arm.J @ np.linalg.solve(arm.M, arm.J.T))
                m_blocks[i] = lam
                tau = command[nj * i : nj * i + nj] - arm.nle
                # J^-T (tau - nle) for 6 joints; its dynamically consistent form Lambda J M^-1 (tau - nle)
                # for redundant arms (equal when J is square).
                jt_inv = np.linalg.solve(arm.J.T, tau) if nj == 6 else lam @ arm.J @ np.linalg.solve(arm.M, tau)
                h_sum[i] = jt_inv + lam @ arm.Jdot_qdot
        h = h_sum.ravel()
        return {
            "nullspace": internal_wrench(ph.ee_wrenches().ravel(), p - p_o),
            "gauss": internal_wrench_gauss(h, p, w_o, m_blocks),
            "reduced": internal_wrench_reduced(h, p, p_o, w_o, m_blocks),
        }

    def _info(self, action: Array, clipped: int, diverged: bool, h: Array, f_ext: Array) -> dict[str, Any]:
        ph, refs = self.physics, self._refs
        h_i = self.true_internal_wrench(h)
        pos_err, rot_err = pose_errors(ph.object_position(), ph.object_rotation(), refs.p, refs.R)
        terms = reward_terms(
            self.reward_weights, h_i, self._h_int_sensors, f_ext, refs.f_contact, pos_err, rot_err, action
        )
        drift = ph.grasp_drift()
        return {
            "reward_terms": terms,
            "internal_wrench": h_i,
            "internal_wrench_desired": self._h_int_sensors.copy(),
            "contact_force": f_ext,
            "contact_force_commanded": refs.f_contact.copy(),
            "position_error": pos_err,
            "rotation_error": rot_err,
            "grasp_drift_position": float(drift[:, 0].max()),
            "grasp_drift_rotation": float(drift[:, 1].max()),
            "torque": action * self.action_scale,
            "action_clipped": clipped,
            "diverged": diverged,
            "time": ph.time,
        } | (
            {"internal_wrench_definitions": self.internal_wrench_definitions(action * self.action_scale)}
            if self.all_internal_wrench_definitions
            else {}
        )

    # --- rendering -----------------------------------------------------------------------------
    def _check_image_size(self) -> None:
        """Reject a width / height outside 1 .. the scene's offscreen buffer (MJCF visual/global offwidth)."""
        buffer = self.physics.model.vis.global_
        for name, value, limit in (("width", self.width, buffer.offwidth), ("height", self.height, buffer.offheight)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 1 <= value <= limit:
                raise ConfigError(
                    f"{name}: expected an integer from 1 to {limit} px (the scene's offscreen buffer), got {value!r}"
                )

    def _offscreen_renderer(self) -> mujoco.Renderer:
        """The offscreen renderer, created on first use; a missing GL backend is a RenderingError saying
        what to install."""
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.physics.model, self.height, self.width)
            except Exception as exc:  # mujoco.FatalError, or the backend's ImportError / RuntimeError
                raise RenderingError(
                    f"offscreen rendering failed with MUJOCO_GL={gl.backend()}: {exc}. {gl.INSTALL_HINT}"
                ) from exc
        return self._renderer

    def render(self) -> NDArray[np.uint8] | None:
        """An RGB image (height, width, 3) from the overview camera, or update the human viewer.

        ``human`` without a display renders offscreen (nothing is shown; a warning was given at
        construction), so the process never dies in GLFW on a headless machine.
        """
        if self.render_mode == "human" and gl.has_display():
            if self._viewer is None:
                from mujoco import viewer  # a plain `import mujoco.viewer` here would shadow the module

                self._viewer = viewer.launch_passive(self.physics.model, self.physics.data)
            self._viewer.sync()
            return None
        if self.render_mode is None:
            return None
        renderer = self._offscreen_renderer()
        renderer.update_scene(self.physics.data, camera="overview")
        image = renderer.render()
        return image if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Release the renderer and viewer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _ring_directions(n: int) -> tuple[tuple[float, float, float], ...]:
    """Grasp directions of n arms spread evenly around the object's x axis, starting at +y."""
    return tuple(
        (0.0, round(math.cos(2 * math.pi * k / n), 12), round(math.sin(2 * math.pi * k / n), 12)) for k in range(n)
    )


def _ring_bases(n: int) -> tuple[tuple[float, float, float], ...]:
    """Base positions for n Philips arms, 0.21 m from the object's axis, matching _ring_directions."""
    return tuple((0.0, 0.21 * d[1], 0.21 * d[2]) for d in _ring_directions(n))
