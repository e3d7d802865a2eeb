"""CoopImpedanceResidual-v2 (and -v1, -v0): a learner modulates (or adds a residual to) the cascade controller.

This module holds the Gymnasium env, :class:`CoopImpedanceResidualEnv`; what it composes lives in the
modules that own it, and every public name of those is importable from here too: the configuration
(:mod:`coop_envs.agents.residual_config`), the observation (:mod:`coop_envs.agents.residual_observation`),
the action's decoding (:mod:`coop_envs.agents.residual_action`) and the counterfactual base rollout
(:mod:`coop_envs.agents.counterfactual`).

Inside, the plant is :class:`coop_envs.env.CoopImpedanceEnv` at 1 kHz (with the plant of a
:mod:`coop_envs.agents.mismatch` config) on the arms of ``ResidualEnvConfig.arm_model`` (the Philips
arm, or with the ``[robots]`` extra the Panda or UR5 pair in their default layout: nj = 6, 7, 6
joints per arm) and the cascade (:class:`coop_envs.baselines.cascade.CascadePolicy`,
with its own nominal models) supplies the **base action** at every physics step. The learner
decides at ``decision_hz`` (default 50 Hz = 20 physics steps per decision); its action ``a`` in
``Box(-1, 1)`` is held until the next decision. Action spaces (``ResidualEnvConfig.residual``):

- ``"setpoint"`` (default): the controller's modulation inputs
  (``CascadeController.set_modulation``), set once per decision, size 6 + 6N + 4 (+ 6N):
  ``d_pose`` = [position_scale a[0:3] (m); rotation_scale a[3:6] (rad)] on the commanded object
  pose; ``d_h_int`` = P (a[6:6+6N] * [internal_force_scale (N); internal_moment_scale (N m)] per arm),
  P = I - G^+ G the projector onto the internal subspace (Ker G, the nominal grasp at the measured
  object rotation), added to the desired internal wrench; ``gain_factors`` = 2^(gain_log2 a) (in
  [0.5, 2]) on the controller's wall stiffness S_env, object stiffness S_o, object damping B_o and
  internal stiffness S_i; with ``torque_channel`` also an EE wrench per arm w = a * [torque_force_scale;
  torque_moment_scale], projected out of the internal subspace, w_ext = (I - P) w, and applied as the
  joint torques tau_res = J^T w_ext (controller's model Jacobian at the decision), so that it can
  compensate gravity and friction deficits but cannot feed the internal wrench. The ``friction``
  channel (2 entries) sets the controller's joint-friction compensation, applied at every physics
  step inside the controller (tau += b qd + c tanh(qd / eps), every joint):
  b = friction_viscous max(a, 0) [N m s/rad], c = friction_coulomb max(a, 0) [N m].
  **Gating** (``gating``): the wall channels (d_pose z, the S_env factor) are zero until contact is
  commanded (the commanded contact force is > 0).
- ``"joint_torque"``: tau = torque_scale * a (N m per joint, nj N entries), added to the base torques;
- ``"ee_wrench"``: a wrench per arm at its end-effector, world axes,
  w_i = [force_scale a_f,i (N); moment_scale a_mu,i (N m)], mapped to joint torques
  tau_i = J_i^T w_i with the controller's model Jacobian J_i at that physics step.

``base="none"`` drops the cascade (the from-scratch learner): the ``joint_torque`` action is then
the whole torque, torque_scale = the torque limits. ``base="cascade_pi"`` is the cascade with the
integral set-point adaptation of ``configs/controllers/cascade_pi.yaml``, ``"cascade_fid"`` with the
online friction identification of ``configs/controllers/cascade_fid.yaml``, ``"cascade_pi_fid"``
with both, ``"cascade_mfid"`` / ``"cascade_pi_mfid"`` the same with the identified link-mass error
compensated as well (``configs/controllers/cascade_mfid.yaml``; :data:`ADAPTIVE_BASES`). With ``a = 0`` the
rollout is bit-identical to the base controller alone on the same plant.

Observation: see :func:`residual_observation_layout` (``env.obs_layout`` maps names to slices): the
current tracking errors, their integrals (reset when contact is commanded), the contact-phase flag,
joint state, base action and last action, a window of the last ``history`` decisions of the
identification signals, and explicit identification features; with ``privileged`` it ends with the
plant's parameters (:func:`privileged_features`), for an asymmetric critic only
(:class:`coop_envs.agents.policies.PrivilegedCriticPolicy`). On the fast path it is one compiled
call (:mod:`coop_envs.agents.obs_kernel`), with ``fast=False`` NumPy (the reference; same bits).

Reward per decision: the terms of :func:`coop_envs.task.reward_terms` (internal wrench, contact
force, pose; the effort term on the action ``a``, named ``residual``) averaged over the decision's
physics steps, plus ``termination`` = -termination_penalty per decision left when the inner env
terminates. With ``reward_baseline="counterfactual"`` the three tracking terms are instead the
**improvement over the base controller alone** on the same plant and seed (a counterfactual base
rollout, the twin: run at reset on the reference path; on the fast path in one compiled call at the first
decision whose action can move the plant, see :meth:`CoopImpedanceResidualEnv.reset`):
(term_agent - term_base) / scale, per decision, with scale the base's mean
|term| over the same phase (before / after the contact command) of that episode, at least
``reward_floor``; so 1 per term and decision means the base's error removed, 0 the base's
behaviour, and the sum over terms is comparable across plants; a negative (harmful) term is
multiplied by ``harm_weight``, so that trading one term's harm for another's equal gain scores
below the base. ``info["reward_terms"]`` holds
the terms and the reward is their sum. Termination and truncation are the inner env's.

The commanded object trajectory couples the commanded wall penetration to the commanded contact
force with the controller's wall model (T5.11 with S_env = ``CascadeConfig.environment``), not
with the plant's: the planner only knows the model, so a stiffer or softer plant wall shows up
as a contact-force error, as on a real set-up.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from coop_envs.agents.counterfactual import TRACKING_TERMS, Counterfactual  # noqa: F401 (re-exported)
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch, load_mismatch
from coop_envs.agents.obs_kernel import OBS_CLIP
from coop_envs.agents.residual_action import (  # noqa: F401 (re-exported)
    GATED_GAIN,
    GATED_POSE,
    SETPOINT_FULL_EXTRA,
    SetpointDecoder,
    action_size,
    setpoint_indices,
)
from coop_envs.agents.residual_config import (  # noqa: F401 (re-exported)
    ADAPTIVE_BASES,
    PHILIPS_TORQUE_SCALE,
    SETPOINT_CHANNELS,
    URDF_TORQUE_SCALE_FRACTION,
    CurriculumConfig,
    ResidualEnvConfig,
    SetpointScales,
    as_env_config,
    base_controller_config,
    residual_scenario,
    with_adaptation,
    with_overrides,
)
from coop_envs.agents.residual_observation import (  # noqa: F401 (re-exported)
    PRIVILEGED_SCALES,
    ResidualObservation,
    privileged_features,
    privileged_size,
    residual_observation_layout,
)
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, Variant
from coop_envs.baselines.fused import RESIDUAL_TERMS, FusedLoop, reward_weight_vector
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from coop_envs import core
from coop_envs.arm_model import EE_FRAME, ArmModel
from coop_envs.chain import chain_from_pinocchio
from coop_envs.config import replace_nested
from coop_envs.env import CoopImpedanceEnv, as_action
from coop_envs.errors import ConfigError
from coop_envs.geometry import orientation_error
from coop_envs.params import SceneParams, load_scene
from coop_envs.robots import joint_count, layout_overrides
from coop_envs.scenarios import References, ScenarioReference
from coop_envs.task import reward_terms

Array = NDArray[np.float64]


class CoopImpedanceResidualEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Residual learning on top of the cascade, on a (possibly mismatched) plant.

    Args:
        config: :class:`ResidualEnvConfig`, a mapping, a YAML path or None (defaults).
        mismatch: overrides ``config.mismatch``: a name, a YAML path or a :class:`MismatchConfig`.
        record: when True, ``info["trace"]`` holds the decision's per-physics-step series (for
            :mod:`coop_envs.agents.evaluate`).
        controller: overrides the base controller config (``config.controller``, else the scenario's);
            either way the controller models this env's arms (``CascadeConfig.for_scene``).
        arm_model: overrides ``config.arm_model`` (``gym.make(..., arm_model="panda")``).
        variant: overrides ``config.variant``, the base controller's variant (``CoopImpedanceResidual-v0``
            registers ``"thesis"``, the thesis-literal cascade; ``-v1`` the default, ``"robust"``).
        rest_reset: the plant env's reset into the welds' rest state (``CoopImpedanceEnv``; ``-v0``
            registers False, the reset of CoopImpedance-v0).
        default_reward_baseline: the reward baseline of a config that leaves it unset (``-v2`` registers
            ``"none"``, no counterfactual twin; ``-v1``, ``-v0`` None: counterfactual; :func:`with_overrides`).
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
        arm_model: str | None = None,
        variant: Variant | None = None,
        rest_reset: bool = True,
        default_reward_baseline: Literal["counterfactual", "none"] | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            modes = self.metadata["render_modes"]
            raise ConfigError(f"render_mode: expected one of {modes} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = cfg = with_overrides(as_env_config(config), arm_model, variant, default_reward_baseline)
        source = cfg.mismatch if mismatch is None else mismatch
        self.mismatch: MismatchConfig = source if isinstance(source, MismatchConfig) else load_mismatch(source)
        self.record = record
        self.fast = fast
        self.rest_reset = rest_reset
        self.scenario = residual_scenario(cfg)
        scene = load_scene()
        self.nominal_scene: SceneParams = replace_nested(
            scene, layout_overrides(cfg.arm_model, scene.n_arms), "arm_model"
        )
        self.controller_config: CascadeConfig = (
            controller if controller is not None else base_controller_config(cfg, self.scenario)
        ).for_scene(self.nominal_scene)
        n = self.nominal_scene.n_arms
        self.n_arms = n
        self.nj = nj = joint_count(cfg.arm_model)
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
        self._policy = CascadePolicy(self.controller_config, n) if cfg.base != "none" else None
        self._loop = FusedLoop(self._policy, self.controller_config, n, self.steps_per_decision) if fast else None
        self._limit = self.inner.action_scale
        self._torque_scale = np.tile(cfg.joint_torque_scale(), n) if cfg.base != "none" else self._limit
        self._wrench_scale = np.tile([cfg.force_scale] * 3 + [cfg.moment_scale] * 3, n)
        self._grasp_o = self.nominal_scene.grasp_points_object()
        self.n_action = action_size(cfg, n, nj)
        self._refs = References.allocate(n)  # the commanded references, for record=True
        self.action_space = spaces.Box(-1.0, 1.0, (self.n_action,), np.float32)
        self._residual = np.zeros(self.n_action)
        self._no_torque = np.zeros(nj * n)
        self._base = np.zeros(nj * n)
        self._inner_obs = np.zeros(self.inner.obs_layout.size, np.float32)
        self._decisions = 0
        self._episodes = 0
        self._contact = False
        self._needs_reset = True
        self._fused = False  # whether the decision begun runs in the fused loop (begin_decision)
        # The controller's own model of the arms (Jacobian, gravity) for the torque channel and features.
        cc = self.controller_config
        g = np.asarray(cc.gravity)
        self._model_arms = [ArmModel(cc.arm, np.asarray(b), g, cc.arm_model, cc.base_rotvec(i))
                            for i, b in enumerate(cc.base_positions[:n])]
        self._counterfactual = Counterfactual(self, CoopImpedanceResidualEnv) if cfg.counterfactual else None
        self._ref_contact_z = self.inner.obs_layout.slices["ref_contact_force"].start + 2  # f_c (z) in the inner obs
        self._reward_vector = reward_weight_vector(cfg.reward)  # the reward weights as the fused decision takes them
        self._observation = ResidualObservation(
            cfg, self.inner.obs_layout, n, nj, self.n_action, self.scenario.duration, cc.environment, self._grasp_o,
            [chain_from_pinocchio(arm.model, EE_FRAME) for arm in self._model_arms], self._limit,
        )
        self.obs_layout = self._observation.layout
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.obs_layout.size,), np.float32)
        self._setpoint = SetpointDecoder(cfg, n, nj, self.inner.obs_layout, self._grasp_o, self._model_arms,
                                         self._observation.kernel, fast)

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
            rest_reset=self.rest_reset,
        )
        self._apply_gear(env, plant)
        env.reference = ScenarioReference(
            env.scenario, self.nominal_scene.grasp_points_object(), self.controller_config.environment.stiffness
        )
        return env

    def _apply_gear(self, env: CoopImpedanceEnv, plant: PlantMismatch) -> None:
        """The plant's motor gains into ``env``'s MuJoCo model (actuator_gear[:, 0])."""
        gear = plant.motor_gear(self.nominal_scene)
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
        env's generator, so that a seeded sequence of episodes is reproducible. With the
        counterfactual reward the base controller alone is run on the same plant and seed: here on
        the reference path (``fast=False``); on the fast path at the first decision whose action can
        move the plant (the first with contact commanded when only the gated wall channels act, so
        never in a scenario without contact), with the same rewards bit for bit (tests).
        """
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset options: expected none, got {sorted(options)}")
        cur = self.config.curriculum
        plant = (self.mismatch.draw(self.np_random, self.nominal_scene) if cur is None
                 else cur.draw(self.mismatch, self.np_random, self.nominal_scene, self._episodes))
        if plant != self.plant:
            if self.fast:  # same MjModel, new parameters (no rebuild)
                self.inner.set_plant(plant.scene(self.nominal_scene), plant.plant_sensor_noise())
                self._apply_gear(self.inner, plant)
            else:
                self.inner.close()
                self.inner = self._make_inner(plant)
            self.plant = plant
        inner_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        if self._counterfactual is not None:
            self._counterfactual.schedule(self, inner_seed)
        obs, inner_info = self.inner.reset(seed=inner_seed)
        self._inner_obs = obs
        if self.config.privileged:
            self._observation.privileged = privileged_features(self.plant, self.nominal_scene, self.inner._bias)
        if self._policy is not None:
            self._policy.reset()
        self._base = self._base_action(obs)
        self._residual[:] = 0.0
        self._observation.integral[:] = 0.0
        self._decisions = 0
        self._episodes += 1
        self._contact = False
        self._needs_reset = False
        out = self._observe(integrate=False, fill_history=True)
        info = self._info(dict.fromkeys((*RESIDUAL_TERMS, "termination"), 0.0), inner_info, "", ())
        if self.record:
            info["trace"] = {}  # no decision taken yet
        return out, info

    def _info(self, terms: dict[str, float], inner: dict[str, Any], reason: str, warnings: tuple[str, ...]
              ) -> dict[str, Any]:
        """The info of ``reset`` (zero reward terms) and ``step``: the decision's reward terms, the inner
        env's state at its last physics step, why the episode ends ("" if it goes on), MuJoCo's warnings
        and the episode's plant."""
        return {
            "reward_terms": terms,
            "internal_wrench": inner["internal_wrench"],
            "contact_force": inner["contact_force"],
            "position_error": inner["position_error"],
            "rotation_error": inner["rotation_error"],
            "diverged": inner["diverged"],
            "termination_reason": reason,
            "mujoco_warnings": warnings,
            "time": inner["time"],
            "plant": self.plant,
        }

    def _base_action(self, obs: NDArray[np.float32]) -> Array:
        """The cascade's normalised action for ``obs``, exactly as CascadePolicy.act gives it."""
        if self._policy is None:
            return np.zeros(self._limit.size)
        return self._policy.act(obs).astype(float)

    def _residual_action(self) -> Array:
        """The held residual as a normalised inner action, at the current physics step."""
        if self.config.residual == "setpoint":
            return self._no_torque  # applied through the controller's modulation inputs
        if self.config.residual == "joint_torque":
            return self._residual * self._torque_scale / self._limit
        assert self._policy is not None
        out = np.empty(self._limit.size)
        core.jt_wrench_into(self._policy.controller.jacobians, self._residual * self._wrench_scale, self._limit, out)
        return out

    def decode_setpoint(self, a: Array) -> tuple[Array, Array, Array, Array, Array]:
        """The modulation of a setpoint action ``a`` at the current state (:meth:`SetpointDecoder.decode`)."""
        return self._setpoint.decode(a, self._inner_obs, self._contact)

    def _apply_setpoint(self) -> None:
        """The held setpoint action as the base controller's modulation (:meth:`SetpointDecoder.apply`)."""
        assert self._policy is not None
        self._setpoint.apply(self._policy.controller, self._residual, self._inner_obs, self._contact)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold ``action`` for one decision (``steps_per_decision`` physics steps).

        With ``fast=True`` the decision is one compiled call
        (:func:`coop_envs.baselines.fused.run_steps`) and the observation another
        (:func:`coop_envs.agents.obs_kernel.observe`); otherwise the Python loop of inner ``env.step``
        calls and the NumPy observation. Both give the same results bit for bit. The native vector env
        (:mod:`coop_envs.agents.vector_env`) calls the two halves around one compiled call for all its envs.
        """
        self.begin_decision(action)
        return self.end_decision(None)

    def begin_decision(self, action: NDArray[np.float32]) -> bool:
        """The decision's first half: the action clipped and held, the twin run when due, the set-point
        applied. True when the decision can run in a batch (the fused loop, no record)."""
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        a = as_action(action, self.action_space.shape)
        np.minimum(np.maximum(a, -1.0, out=self._residual), 1.0, out=self._residual)  # clip (a is finite)
        cf = self._counterfactual
        if cf is not None and cf.due(self._contact):
            cf.run(self, cf.seed)
        if self.config.residual == "setpoint" and self._policy is not None:
            self._apply_setpoint()
        self._fused = self._loop is not None and self._loop.available(self.inner)
        return self._fused and not self.record

    def end_decision(self, ran: tuple[int, int, dict[str, Any]] | None
                     ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """The decision's second half: ``ran``, its (steps, code, info) from a batch, or None: run it here;
        then the reward terms, info and observation, what :meth:`step` returns."""
        trace: dict[str, list[Any]] = {}
        if ran is not None:
            assert self._loop is not None
            sums, terminated, truncated, info = self._loop.decision_result(self, *ran, None, trace)
        elif self._fused:
            assert self._loop is not None
            sums, terminated, truncated, info = self._loop.decision(self, trace)
        else:
            sums, terminated, truncated, info = self._python_decision(trace)
        self._decisions += 1
        decision_terms = {k: v / self.steps_per_decision for k, v in sums.items()}
        cf = self._counterfactual
        if cf is not None:
            contact_end = float(self._inner_obs[self._ref_contact_z]) > 0.0
            cf.improve(decision_terms, self._decisions - 1, contact_end, self.config.harm_weight)
        if self.config.action_penalty is not None:
            decision_terms["residual"] = -self.config.action_penalty * float(np.mean(np.abs(self._residual)))
        left = max(self.decisions_per_episode - self._decisions, 0)
        decision_terms["termination"] = -self.config.termination_penalty * left if terminated else 0.0
        reward = float(sum(decision_terms.values()))
        if terminated or truncated:
            self._needs_reset = True
        out = self._info(decision_terms, info, self._termination_reason(info, terminated, truncated),
                         info.get("mujoco_warnings", ()))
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
                _record_step(self.inner, self._refs, trace, info, sum(terms.values()) / self.steps_per_decision)
            self._inner_obs = obs
            if terminated or truncated:
                break
            self._base = self._base_action(obs)
        info = {**info, "mujoco_warnings": tuple(mujoco_warnings)}
        return sums, terminated, truncated, info

    def _observe(self, integrate: bool, fill_history: bool = False) -> NDArray[np.float32]:
        """The learner's observation (:meth:`ResidualObservation.observe`, with ``fast=False``
        :meth:`ResidualObservation.observe_reference`; the same bits), updating the contact flag."""
        observe = self._observation.observe if self.fast else self._observation.observe_reference
        obs, self._contact = observe(self._inner_obs, self._base, self._residual, self._contact, integrate,
                                     fill_history)
        return obs

    def render(self) -> NDArray[np.uint8] | None:
        """The plant env's frame (see :meth:`CoopImpedanceEnv.render`), rendered once per decision."""
        return self.inner.render()

    def close(self) -> None:
        """Close the plant env (and the counterfactual twin)."""
        self.inner.close()
        if self._counterfactual is not None:
            self._counterfactual.close()


def _record_step(inner: CoopImpedanceEnv, refs: References, trace: dict[str, list[Any]], info: dict[str, Any],
                 reward: float) -> None:
    """Append one physics step of the plant env ``inner`` to ``trace`` (the fields of
    coop_envs.baselines.evaluate.Rollout); ``refs``: a buffer for the commanded references."""
    ph = inner.physics
    inner.reference.evaluate(info["time"], refs)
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
