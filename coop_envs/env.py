"""CoopImpedance-v1: the Gymnasium environment (physics + scenario task + observation/reward).

Action: normalised actuator commands in [-1, 1]^(6N), scaled by ``coop_envs.scene.action_scale(scene)``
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
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from coop_envs import allocator, core, gl, mjwarnings, observation, rendering
from coop_envs.arm_model import ArmModel, scene_arm_models
from coop_envs.config import from_dict, load_yaml, replace_nested
from coop_envs.errors import ConfigError, InvalidActionError
from coop_envs.geometry import (
    rotvec_to_matrix,
)
from coop_envs.kinematics import place_at_grasps
from coop_envs.mjcall import mj_step_address
from coop_envs.observation import MEASURED_PARTS, ObservationLayout, observation_layout  # noqa: F401 (re-exported)
from coop_envs.params import URDF_ARMS, SceneParams, check_episode_steps, load_scene
from coop_envs.physics import CoopPhysics
from coop_envs.robots import layout_overrides
from coop_envs.scenarios import References, ScenarioConfig, ScenarioReference, load_scenario
from coop_envs.scene import action_scale
from coop_envs.task import (
    RewardWeights,
    SensorNoise,
    TerminationLimits,
    termination_reason,
)

Array = NDArray[np.float64]

DEFAULT_SCENARIO = "wall_all_loops"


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
        fast: the compiled step and the settle's fast path at reset; False: the reference (NumPy)
            step and settle, with the same bits.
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
        self.scene: SceneParams = _scene_of(scene, scene_overrides, n_arms, arm_model)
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
        self._ik_arms = _ik_arms(self.scene)
        self.obs_layout = observation_layout(n, self.scene.arm_model)
        self.action_scale = action_scale(self.scene)
        self.action_space = spaces.Box(-1.0, 1.0, self.action_scale.shape, np.float32)
        # Bounds: the whole finite float32 range (Gymnasium's checker rejects infinite bounds).
        big = float(np.finfo(np.float32).max)
        self.observation_space = spaces.Box(-big, big, (self.obs_layout.size,), np.float32)
        self.dt = self.scene.timestep
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        rendering.check_image_size(self)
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
        core.build_env_buffers(self)
        self._steps = 0
        self._max_steps = 0
        self._needs_reset = True
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None

    # --- the compiled core (fast path) ---------------------------------------------------------

    def set_plant(self, scene: SceneParams, sensor_noise: SensorNoise | None = None) -> None:
        """Switch to another plant of the same structure without rebuilding the env (e.g. a mismatch drawn
        per episode): ``scene``'s MuJoCo model is copied into the existing one
        (:meth:`CoopPhysics.set_scene`), the sensor model replaced; takes effect at the next reset.
        The result is the same env as one constructed with this scene and sensor noise.
        """
        p0 = np.array(self.scenario.initial_pose.position)
        self.physics.set_scene(scene, p0, rotvec_to_matrix(np.array(self.scenario.initial_pose.rotvec)))
        if scene.arm != self.scene.arm or scene.base_positions != self.scene.base_positions:
            self._ik_arms = _ik_arms(scene)
        self.scene = scene
        self.sensor_noise = _as_config(SensorNoise, sensor_noise, "sensor_noise")
        self._delay_buffer = np.zeros((self.sensor_noise.delay_steps, self._measured.size))
        self.action_scale = action_scale(scene)
        self._grasp_o = scene.grasp_points_object()
        core.build_env_buffers(self)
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
        """The scenario's references now (read-only; :func:`coop_envs.observation.current_references`)."""
        return observation.current_references(self)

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
        ph = self.physics
        ph.reset()
        mjwarnings.take()  # drop warnings of the previous episode
        place_at_grasps(ph, self.scene, self._ik_arms, p_o, r_o, self.rest_reset, self.fast)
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
            observation.mocap_noise(self)
            if noise.delay_steps:
                self._delay_measured(self._obs32)
            return self._obs32.copy(), observation.reset_info(self._info_fast(0, False))
        h = self.physics.ee_wrenches().ravel().copy()
        f_ext = self.physics.wall_force()
        obs = observation.observe(self, h, f_ext)
        self._h_int_sensors[:] = self._refs.h_int
        info = observation.info_reference(self, np.zeros(self.action_space.shape), 0, False, h, f_ext)
        return obs, observation.reset_info(info)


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
        obs = observation.observe(self, h, f_ext)
        info = observation.info_reference(self, a, clipped, diverged, h, f_ext)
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
        observation.mocap_noise(self)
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

    def _termination_reason(self, diverged: bool, info: dict[str, Any]) -> str:  # see task.termination_reason
        return termination_reason(self, diverged, info)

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

    def _info_fast(self, clipped: int, diverged: bool) -> dict[str, Any]:  # called by coop_envs.baselines.fused
        return observation.info_fast(self, clipped, diverged)

    # --- observation and info ------------------------------------------------------------------

    def _delay_measured(self, obs: NDArray[Any]) -> None:  # called by coop_envs.baselines.fused
        observation.delay_measured(self, obs)

    def true_internal_wrench(self, h: Array | None = None) -> Array:
        """h_I = (I - G^+ G) h (T3.43) on the true state: :func:`coop_envs.allocator.true_internal_wrench`."""
        return allocator.true_internal_wrench(self, h)

    def internal_wrench_definitions(self, command: Array) -> dict[str, Array]:
        """The three internal-wrench definitions: :func:`coop_envs.allocator.internal_wrench_definitions`."""
        return allocator.internal_wrench_definitions(self, command)

    # --- rendering -----------------------------------------------------------------------------

    def render(self) -> NDArray[np.uint8] | None:
        """An RGB image (height, width, 3) from the overview camera, or update the human viewer
        (:func:`coop_envs.rendering.render`)."""
        return rendering.render(self)

    def close(self) -> None:
        """Release the renderer and viewer."""
        rendering.close(self)


def _ring_directions(n: int) -> tuple[tuple[float, float, float], ...]:
    """Grasp directions of n arms spread evenly around the object's x axis, starting at +y."""
    return tuple(
        (0.0, round(math.cos(2 * math.pi * k / n), 12), round(math.sin(2 * math.pi * k / n), 12)) for k in range(n)
    )


def _ring_bases(n: int) -> tuple[tuple[float, float, float], ...]:
    """Base positions for n Philips arms, 0.21 m from the object's axis, matching _ring_directions."""
    return tuple((0.0, 0.21 * d[1], 0.21 * d[2]) for d in _ring_directions(n))


def _ik_arms(scene: SceneParams) -> list[ArmModel]:
    """The plant's true arm kinematics (Pinocchio), used only to place the arms at their grasps at reset."""
    return scene_arm_models(scene) if scene.arm_model != "ideal" else []


def _scene_of(scene: SceneParams | str | Path | None, scene_overrides: Mapping[str, Any] | None, n_arms: int | None,
              arm_model: str | None) -> SceneParams:
    """The env's scene from its constructor arguments: ``scene`` with ``scene_overrides``; ``n_arms`` and
    ``arm_model`` as shortcuts (a URDF arm takes its default base layout, N arms spread on a ring)."""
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
    return replace_nested(params, overrides, "scene_overrides")
