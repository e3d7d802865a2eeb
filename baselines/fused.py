"""One compiled call for many physics steps: env core, ``mj_step`` and the controller's compiled step.

:func:`run_steps` runs up to ``n`` physics steps of a fast :class:`coop_envs.env.CoopImpedanceEnv` with
a controller computing the base action from each observation (the cascade's
``coop_envs.baselines.kernel.controller_step``, or the ideal manipulators' impedance
``coop_envs.baselines.ideal_kernel.ideal_step``), plus a residual held over the call, entirely in
compiled code: per step the env's
pre-step work, ``mj_step`` (called through its address, see :mod:`coop_envs.mjcall`), the env's
post-step work (observation, info, reward terms, termination), optional per-step records, and the
controller for the next step. It is what the residual env's decision and the CLI's cascade rollouts
use; the results equal the Python loop of ``env.step(policy.act(obs))`` bit for bit (tests/test_fused.py),
because both call the same compiled functions in the same order. :class:`FusedBatch` runs the calls of
several envs (a native vector env's decisions, :mod:`coop_envs.agents.vector_env`) as one compiled call,
:func:`run_batch`, which calls :func:`run_steps` per env: the same function, the same bits.

Where ``mj_step`` cannot be called from compiled code (:func:`coop_envs.mjcall.mj_step_address` is
None) or the env draws motion-capture noise (not compiled), :class:`FusedLoop` falls back to the Python
loop of the same steps.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from coop_envs.baselines import ideal_kernel, kernel, linalg, nullspace
from coop_envs.baselines.cascade import CascadeController, CascadePolicy
from coop_envs.baselines.config import CascadeConfig
from coop_envs.baselines.ideal import IdealImpedanceController, IdealImpedancePolicy
from coop_envs.baselines.ideal_kernel import ideal_step
from coop_envs.baselines.kernel import controller_step
from numba import njit
from numba.typed import List
from numpy.typing import NDArray

from coop_envs import chain, core, mjcall
from coop_envs.env import CoopImpedanceEnv
from coop_envs.mjcall import cache_depends_on, mj_step_address
from coop_envs.task import RewardWeights

Array = NDArray[np.float64]

# Return codes of run_steps (with the number of steps done).
RUNNING, TERMINATED, TRUNCATED, DIVERGED = 0, 1, 2, 3
# The controller run_steps calls for the base action.
NO_CONTROLLER, CASCADE, IDEAL = 0, 1, 2
STEPS = {controller_step: CASCADE, ideal_step: IDEAL}  # compiled step -> its run_steps code
# Columns of a record row (per physics step): see record_width.
REC_TIME, REC_REWARD, REC_CLIPPED, REC_DRIFT = 0, 1, 2, 3  # drift: 2 columns; then the vectors


def record_width(n_arms: int, nu: int) -> int:
    """Columns of a record row: time, reward, clipped, drift (2), pos error (3), rot error (3),
    h_I (6n), h_Id (6n), f (3), f_c (3), torque (nu, the actuator commands)."""
    return 17 + 12 * n_arms + nu


def record_series(rec: Array, n_arms: int) -> dict[str, Array]:
    """Record rows (steps, record_width) as the series of coop_envs.baselines.evaluate.Rollout (copies)."""
    v, n6 = 11, 6 * n_arms
    cols = {
        "time": REC_TIME, "internal_wrench": slice(v, v + n6), "internal_wrench_desired": slice(v + n6, v + 2 * n6),
        "contact_force": slice(v + 2 * n6, v + 2 * n6 + 3),
        "contact_force_commanded": slice(v + 2 * n6 + 3, v + 2 * n6 + 6),
        "object_position_error": slice(5, 8), "object_rotation_error": slice(8, 11),
        "torque": slice(v + 2 * n6 + 6, None), "grasp_drift": slice(REC_DRIFT, REC_DRIFT + 2),
        "reward": REC_REWARD, "clipped": REC_CLIPPED,
    }
    return {k: rec[:, c].copy() for k, c in cols.items()}


@njit(cache=True)
def _record(rec: np.ndarray, k: int, info: np.ndarray, obs_refs: np.ndarray, qpos: np.ndarray, oq: int,
            n: int, reward: float, clipped: int) -> None:
    """Row k of ``rec`` from the step's info buffer and state (fields of baselines.evaluate.Rollout)."""
    row = rec[k]
    row[REC_TIME] = obs_refs[-1]
    row[REC_REWARD] = reward
    row[REC_CLIPPED] = clipped
    row[REC_DRIFT] = info[core.K_DRIFT_POS]
    row[REC_DRIFT + 1] = info[core.K_DRIFT_ROT]
    for j in range(3):
        row[5 + j] = obs_refs[core.T_P + j] - qpos[oq + j]
    # e(R_o, R_c) (T3.13), R_o from qpos's quaternion (as physics.object_rotation())
    row[8], row[9], row[10] = core.orientation_error_vec(core.quat_to_rot(qpos[oq + 3:oq + 7]),
                                                         obs_refs[core.T_R:core.T_R + 9])
    v = core.K_VECTORS
    for j in range(6 * n):
        row[11 + j] = info[v + j]  # h_I
        row[11 + 6 * n + j] = info[v + 6 * n + j]  # h_Id
    for j in range(3):
        row[11 + 12 * n + j] = info[v + 12 * n + 3 + j]  # f
        row[14 + 12 * n + j] = info[v + 12 * n + j]  # f_c
    for j in range(row.shape[0] - 17 - 12 * n):
        row[17 + 12 * n + j] = info[v + 12 * n + 6 + j]  # torque


@njit(cache=True)
def run_steps(
    step_addr: int, m_addr: int, d_addr: int,
    ii: np.ndarray, pp: np.ndarray, views: tuple, backup: tuple, table: np.ndarray, row0: int,
    noise: np.ndarray, use_noise: bool, h: np.ndarray, obs: np.ndarray, act: np.ndarray, info: np.ndarray,
    work: tuple,
    controller: int, st: tuple, prm: tuple, cascade_st: tuple, cascade_prm: tuple, mod: np.ndarray, tau: np.ndarray,
    ctrl_scale: np.ndarray,
    base: np.ndarray, residual: np.ndarray, res_mode: int, wrench: np.ndarray, limit: np.ndarray,
    jac: np.ndarray, action: np.ndarray,
    weights: np.ndarray, effort_action: np.ndarray, sums: np.ndarray,
    n: int, steps_done: int, max_steps: int, rec: np.ndarray, record: bool, clipped_out: np.ndarray,
    measured: np.ndarray, delay_buf: np.ndarray, delay_pos: np.ndarray, states: np.ndarray, record_states: bool,
) -> tuple[int, int]:
    """Up to ``n`` physics steps; returns (steps taken, code RUNNING/TERMINATED/TRUNCATED/DIVERGED).

    Per step: action = base + residual (normalised; ``res_mode`` 1: the residual is recomputed from
    the EE wrenches ``wrench`` (6n,) through the controller's Jacobians ``jac`` (n, 6, nj) at its last
    step, tau_i = J_i^T w_i, divided by ``limit``); env pre-step, mj_step, post-step at reference row
    row0 + k + 1 with noise row k; reward terms with ``weights`` (RewardWeights order) on
    ``effort_action`` added to ``sums`` (4); optional record row; then, unless the episode ended, the
    controller on the new observation (``controller``: NO_CONTROLLER, CASCADE or IDEAL, the kind of
    step in (st, prm, mod, tau)): base = float32(tau / ctrl_scale). ``cascade_st``, ``cascade_prm``: a
    cascade's packed state and params (for CASCADE the same as st, prm), unpacked once per call. A
    sensor delay (``delay_buf`` rows > 0) shifts the observation's ``measured`` entries through the
    ring buffer first. With ``record_states``, row k of ``states`` gets the step's observation (as
    float64) and then qpos.
    On DIVERGED the step's post-step work is left to the caller (state restore needs Python);
    ``sums`` and the records are not touched.
    """
    n_arms = ii[core.I_N]
    oq = ii[core.I_OBJ_QPOS]
    qpos = views[0]
    kst, kprm = kernel.unpack(cascade_st, cascade_prm)
    terms = np.empty(4)
    row = row0
    for k in range(n):
        if res_mode == 1:
            core.jt_wrench_into(jac, wrench, limit, residual)
        for j in range(action.shape[0]):
            action[j] = base[j] + residual[j]
        clipped, code = core.step_once(step_addr, m_addr, d_addr, action, ii, pp, views, backup, table, row,
                                       noise[k], use_noise, h, obs, act, info, work)  # action finite: no -1
        clipped_out[0] = clipped
        if code == 1:
            return k, DIVERGED
        row += 1
        if delay_buf.shape[0] > 0:
            delay_pos[0] = core.delay_measured(obs, measured, delay_buf, delay_pos[0])
        reward = core.accumulate_terms(weights, info, effort_action, n_arms, sums, terms)
        if record:
            _record(rec, k, info, table[row], qpos, oq, n_arms, reward, clipped)
        if record_states:
            record_state(states[k], obs, qpos)
        if code == 2:
            return k + 1, TERMINATED
        if steps_done + k + 1 >= max_steps:
            return k + 1, TRUNCATED
        if controller != NO_CONTROLLER:
            if controller == CASCADE:
                kernel.step_unpacked(obs, kst, kprm, mod, tau)
            else:
                ideal_step(obs, st, prm, mod, tau)
            for j in range(base.shape[0]):
                base[j] = np.float64(np.float32(tau[j] / ctrl_scale[j]))
    return n, RUNNING


@njit(cache=True)
def record_state(row: np.ndarray, obs: np.ndarray, qpos: np.ndarray) -> None:
    """row = [observation (float64), qpos] (see record_state_width)."""
    m = obs.shape[0]
    for j in range(m):
        row[j] = obs[j]
    for j in range(qpos.shape[0]):
        row[m + j] = qpos[j]


@njit(cache=True)
def run_decisions(
    step_addr: int, m_addr: int, d_addr: int,
    ii: np.ndarray, pp: np.ndarray, views: tuple, backup: tuple, table: np.ndarray, row0: int,
    noise_all: np.ndarray, noise: np.ndarray, use_noise: bool, h: np.ndarray, obs: np.ndarray, act: np.ndarray,
    info: np.ndarray, work: tuple,
    controller: int, st: tuple, prm: tuple, cascade_st: tuple, cascade_prm: tuple, mod: np.ndarray, tau: np.ndarray,
    ctrl_scale: np.ndarray, base: np.ndarray, residual: np.ndarray, wrench: np.ndarray, limit: np.ndarray,
    jac: np.ndarray, action: np.ndarray, weights: np.ndarray, effort_action: np.ndarray, sums: np.ndarray,
    per: int, steps_done: int, max_steps: int, rec: np.ndarray, clipped_out: np.ndarray,
    measured: np.ndarray, delay_buf: np.ndarray, delay_pos: np.ndarray, states: np.ndarray,
    flag_at: int, sums_out: np.ndarray, flag_out: np.ndarray,
) -> tuple[int, int, int]:
    """Decisions of ``per`` physics steps each (:func:`run_steps` with the residual ``residual`` held,
    no records) until the episode ends or ``sums_out``'s rows are filled; returns (decisions finished,
    steps taken, code of the last :func:`run_steps`).

    Row d of ``sums_out`` gets decision d's reward-term sums (4), ``flag_out[d]`` whether the
    observation's entry ``flag_at`` is > 0 at its end. ``noise_all`` (steps, 6n): the white noise of
    every step from ``steps_done`` on, copied into ``noise`` (per, 6n) per decision. On DIVERGED the
    decision being run is not finished (its partial sums are in ``sums``; see :func:`run_steps`)."""
    row = row0
    taken = 0
    code = RUNNING
    for d in range(sums_out.shape[0]):
        for j in range(4):
            sums[j] = 0.0
        if use_noise:
            for r in range(per):
                for j in range(noise.shape[1]):
                    noise[r, j] = noise_all[taken + r, j]
        k, code = run_steps(step_addr, m_addr, d_addr, ii, pp, views, backup, table, row, noise, use_noise, h, obs,
                            act, info, work, controller, st, prm, cascade_st, cascade_prm, mod, tau, ctrl_scale,
                            base, residual, 0, wrench, limit, jac, action, weights, effort_action, sums, per,
                            steps_done + taken, max_steps, rec, False, clipped_out, measured, delay_buf, delay_pos,
                            states, False)
        row += k
        taken += k
        if code == DIVERGED:
            return d, taken, code
        for j in range(4):
            sums_out[d, j] = sums[j]
        flag_out[d] = obs[flag_at] > 0.0
        if code != RUNNING:
            return d + 1, taken, code
    return sums_out.shape[0], taken, code


def record_state_width(env: CoopImpedanceEnv) -> int:
    """Columns of a state record row of ``env``: its observation size plus nq."""
    return env.obs_layout.size + env.physics.model.nq


for _fn in (_record, run_steps, run_decisions):
    cache_depends_on(_fn, core, mjcall, kernel, chain, linalg, nullspace, ideal_kernel)

RESIDUAL_TERMS = ("internal_wrench", "contact_force", "pose", "residual")
"""Names of the residual env's reward terms summed over a decision (RewardWeights order, effort = residual)."""


def reward_weight_vector(w: RewardWeights) -> Array:
    """RewardWeights as the compiled loops take them: internal, contact, pose, effort, moment and rotation
    scales, squared (1.0 / 0.0)."""
    return np.array([w.internal_wrench, w.contact_force, w.pose, w.effort, w.moment_scale, w.rotation_scale,
                     float(w.squared)])


@functools.cache
def _typing_cascade() -> tuple[tuple, tuple]:
    """(state, params) of a default two-arm cascade: run_steps' cascade arguments when the ideal
    manipulators' impedance is the controller (never stepped)."""
    c = CascadeController(CascadeConfig(), 2)
    return c.state, c.params


class FusedLoop:
    """Runs physics steps of a fast :class:`CoopImpedanceEnv` with its controller in one compiled call.

    Works on the env's compiled-core buffers (its ``_ii``, ``_pp``, ``_views``, ... : this class is the
    env core's only other user) and on the controller's kernel state (``kernel_args()``).

    Args:
        policy: the cascade or the ideal manipulators' impedance supplying the base action, or None
            (no base: zero base action; a cascade of ``config`` is still built, only to give the
            compiled loop its types).
        config: the cascade config when ``policy`` is None (its torque limits normalise the base action).
        n_arms: number of arms.
        max_steps: the most physics steps of one call (noise and record buffers).
    """

    def __init__(self, policy: CascadePolicy | IdealImpedancePolicy | None, config: CascadeConfig | None, n_arms: int,
                 max_steps: int) -> None:
        self.policy = policy
        self.controller: CascadeController | IdealImpedanceController
        if policy is None:
            if config is None:
                raise ValueError("FusedLoop: expected a policy or a cascade config, got neither")
            self.controller = CascadeController(config, n_arms)
            self.ctrl_scale = np.tile(config.torque_limits(), n_arms)
        else:
            self.controller = policy.controller
            self.ctrl_scale = np.asarray(policy._scale, dtype=float)  # what the policy's act divides by
        # run_steps unpacks a cascade's buffers: this one's, or (ideal manipulators) a default two-arm
        # cascade's, which only gives the compiled loop its types.
        self._cascade_args = ((self.controller.state, self.controller.params)
                              if isinstance(self.controller, CascadeController) else _typing_cascade())
        fn = self.controller.kernel_args()[0]
        self._kind = NO_CONTROLLER if policy is None else STEPS.get(fn, NO_CONTROLLER)
        self._compiled = fn in STEPS
        # The Jacobians an EE-wrench residual goes through (the cascade's; none for ideal EEs).
        self._jacobians = (self.controller.jacobians if isinstance(self.controller, CascadeController)
                           else np.zeros((n_arms, 6, 0)))
        nu = self.ctrl_scale.size
        self.n_arms = n_arms
        self.n6 = 6 * n_arms
        self._zero_noise = np.zeros((max_steps, self.n6))
        self._batch_noise = np.zeros((max_steps, self.n6))  # FusedBatch's copy of a call's white noise
        self._action = np.zeros(nu)
        self._residual = np.zeros(nu)
        self._wrench = np.zeros(self.n6)
        self._sums = np.zeros(4)
        self._terms = np.zeros(4)
        self._clipped = np.zeros(1, dtype=np.int64)
        self._delay_pos = np.zeros(1, dtype=np.int64)
        self._no_record = np.zeros((1, record_width(n_arms, nu)))
        self._decision_record = np.zeros((max_steps, record_width(n_arms, nu)))
        self._no_states = np.zeros((1, 1))

    def _draw_noise(self, env: CoopImpedanceEnv, steps: int) -> tuple[Any, NDArray[np.float64]]:
        """The generator's state and the white sensor noise of ``steps`` steps drawn up front (the env's
        generator, as its steps draw it), or (None, zeros) without white noise."""
        if not env._white_noise:
            return None, self._zero_noise
        rng = env.np_random
        state = rng.bit_generator.state
        return state, rng.normal(0.0, 1.0, (steps, self.n6))

    def available(self, env: CoopImpedanceEnv) -> bool:
        """True when ``env`` can run compiled: fast path, no motion-capture noise, mj_step callable, and
        the controller's step is one this loop calls (``controller_step`` or ``ideal_step``)."""
        return env.fast and not env._mocap_noise and self._compiled and mj_step_address() is not None

    def run(self, env: CoopImpedanceEnv, n: int, base: Array, residual: Array | None, wrench: Array | None,
            weights: Array, effort_action: Array, record: Array | None,
            states: Array | None = None) -> tuple[int, int, dict[str, Any]]:
        """Up to ``n`` steps (see :func:`run_steps`); returns (steps, code, info of the last step).

        ``record`` (n, record_width) and ``states`` (n, record_state_width) receive per-step rows
        when given.

        ``base`` (6n,) is updated in place with the controller's next base action; ``residual`` (6n,,
        normalised) or ``wrench`` (6n, EE wrenches through the controller's Jacobians) is held;
        reward-term sums are in ``self.sums`` afterwards (zeroed first). The env's step counter,
        reference row, random generator (the white noise is drawn for ``n`` steps up front and the
        generator rewound to the steps taken) and episode flags are brought up to date.
        """
        ph = env.physics
        state, noise, mode = self.prepare(env, n, residual, wrench)
        _fn, st, prm, mod, tau = self.controller.kernel_args()  # _fn: the step self._kind names
        rec = record if record is not None else self._no_record
        k, code = run_steps(
            mj_step_address(), ph.model._address, ph.data._address,
            env._ii, env._pp, env._views, env._backup, env._table, env._row,
            noise, env._white_noise, env._h, env._obs32, env._act, env._info_buf, env._work,
            self._kind, st, prm, *self._cascade_args, mod, tau, self.ctrl_scale,
            base, self._residual, mode, self._wrench, env.action_scale, self._jacobians, self._action,
            weights, effort_action, self._sums, n, env._steps, env._max_steps, rec, record is not None, self._clipped,
            env._measured, env._delay_buffer, self._delay_pos,
            states if states is not None else self._no_states, states is not None,
        )
        return self.finish(env, n, k, code, state, noise, weights, effort_action, record, states)

    def prepare(self, env: CoopImpedanceEnv, n: int, residual: Array | None, wrench: Array | None
                ) -> tuple[Any, Array, int]:
        """The Python half before :func:`run_steps` (of :meth:`run` and of :class:`FusedBatch`): the white
        noise of ``n`` steps drawn, the residual (or EE wrench) held, the sums zeroed; returns (the
        generator's state before the draw, the noise, the residual mode)."""
        state, noise = self._draw_noise(env, n)
        self._delay_pos[0] = env._delay_pos
        mode = 0
        if wrench is not None:
            self._wrench[:] = wrench
            mode = 1
        else:
            self._residual[:] = residual if residual is not None else 0.0
        self._sums[:] = 0.0
        return state, noise, mode

    def finish(self, env: CoopImpedanceEnv, n: int, k: int, code: int, state: Any, noise: Array, weights: Array,
               effort_action: Array, record: Array | None, states: Array | None) -> tuple[int, int, dict[str, Any]]:
        """The Python half after :func:`run_steps` returned (``k``, ``code``) (of :meth:`run` and of
        :class:`FusedBatch`): the env's counters, a diverged step finished, the generator rewound to the
        steps taken; returns (steps, code, info of the last step)."""
        ph = env.physics
        env._delay_pos = int(self._delay_pos[0])
        env._steps += k
        env._row += k
        diverged = code == DIVERGED
        if diverged:
            reward = self._finish_diverged(env, noise[k], weights, effort_action)
            if record is not None:
                _record(record, k, env._info_buf, env._table[env._row], ph.data.qpos, env._ii[core.I_OBJ_QPOS],
                        self.n_arms, reward, int(self._clipped[0]))
            if states is not None:
                record_state(states[k], env._obs32, ph.data.qpos)
            k += 1
        if env._white_noise and k < n:
            env.np_random.bit_generator.state = state
            env.np_random.normal(0.0, 1.0, (k, self.n6))
        if code != RUNNING:
            env._needs_reset = True
        return k, code, env._info_fast(int(self._clipped[0]), diverged)

    def _finish_diverged(self, env: CoopImpedanceEnv, noise_row: Array, weights: Array, effort_action: Array) -> float:
        """Finish a step :func:`run_steps` left DIVERGED as env.step does (restore, observe at the old
        reference row with the step's noise ``noise_row``); adds its reward terms to ``self.sums`` and
        returns their sum."""
        env._steps += 1
        env.physics.restore(float(env._table[env._row, -1]))
        env._noise[:] = noise_row
        env._post(False, env._row)
        if env.sensor_noise.delay_steps:
            env._delay_measured(env._obs32)
        return core.accumulate_terms(weights, env._info_buf, effort_action, self.n_arms, self._sums, self._terms)

    def episode_sums(self, env: CoopImpedanceEnv, per: int, base: Array, weights: Array, flag_at: int,
                     sums_out: Array, flag_out: NDArray[np.bool_]) -> int:
        """The rest of ``env``'s episode with the controller alone (zero residual), in decisions of
        ``per`` physics steps, in one compiled call (:func:`run_decisions`): row d of ``sums_out``
        (decisions, 4) gets decision d's reward-term sums with ``weights`` (zero effort action),
        ``flag_out[d]`` whether observation entry ``flag_at`` is > 0 at its end; returns the decisions
        taken. The same steps, sums and flags as :meth:`run` called per decision, bit for bit
        (tests/test_fused.py): the white noise of all the steps is drawn up front (the generator
        rewound to the steps taken), a diverged step is finished in Python as :meth:`run` does.
        ``base`` is updated in place as in :meth:`run`."""
        ph = env.physics
        rng, white = env.np_random, env._white_noise
        total = per * sums_out.shape[0]
        state, noise_all = self._draw_noise(env, total)
        self._delay_pos[0] = env._delay_pos
        self._residual[:] = 0.0
        _fn, st, prm, mod, tau = self.controller.kernel_args()
        d, k, code = run_decisions(
            mj_step_address(), ph.model._address, ph.data._address,
            env._ii, env._pp, env._views, env._backup, env._table, env._row,
            noise_all, self._zero_noise[:per] if not white else np.empty((per, self.n6)), white,
            env._h, env._obs32, env._act, env._info_buf, env._work,
            self._kind, st, prm, *self._cascade_args, mod, tau, self.ctrl_scale,
            base, self._residual, self._wrench, env.action_scale, self._jacobians, self._action,
            weights, self._residual, self._sums, per, env._steps, env._max_steps, self._no_record, self._clipped,
            env._measured, env._delay_buffer, self._delay_pos, self._no_states, flag_at, sums_out, flag_out,
        )
        env._delay_pos = int(self._delay_pos[0])
        env._steps += k
        env._row += k
        if code == DIVERGED:
            self._finish_diverged(env, noise_all[k] if white else self._zero_noise[0], weights, self._residual)
            sums_out[d] = self._sums
            flag_out[d] = env._obs32[flag_at] > 0.0
            d, k = d + 1, k + 1
        if white and k < total:
            rng.bit_generator.state = state
            rng.normal(0.0, 1.0, (k, self.n6))
        if code != RUNNING:
            env._needs_reset = True
        return d

    @property
    def sums(self) -> Array:
        """Reward-term sums of the last :meth:`run` (RewardWeights order)."""
        return self._sums

    def decision(self, renv: Any, trace: dict[str, Any]) -> tuple[dict[str, float], bool, bool, dict[str, Any]]:
        """One decision of a :class:`coop_envs.agents.residual_env.CoopImpedanceResidualEnv` (its fields
        ``inner``, ``config``, ``_reward_vector`` (:func:`reward_weight_vector`), ``_base``, ``_residual``
        and scales): reward-term sums, terminated, truncated and the last inner info, exactly as its
        Python loop gives them; with ``renv.record`` the per-step series go into ``trace`` (arrays; the
        reward per step divided by the steps per decision)."""
        residual, wrench, rec = self.decision_inputs(renv)
        k, code, info = self.run(renv.inner, renv.steps_per_decision, renv._base, residual, wrench,
                                 renv._reward_vector, renv._residual, rec)
        return self.decision_result(renv, k, code, info, rec, trace)

    def decision_inputs(self, renv: Any) -> tuple[Array | None, Array | None, Array | None]:
        """(residual, EE wrench, record buffer) of ``renv``'s decision: the held action as the inner
        env's normalised residual, or as EE wrenches (``ee_wrench``); the buffer with ``renv.record``."""
        if renv.config.residual in ("joint_torque", "setpoint"):  # setpoint: zero torque, set via modulation
            residual, wrench = renv._residual_action(), None
        else:
            residual, wrench = None, renv._residual * renv._wrench_scale
        return residual, wrench, self._decision_record if renv.record else None

    def decision_result(self, renv: Any, k: int, code: int, info: dict[str, Any], rec: Array | None,
                        trace: dict[str, Any]) -> tuple[dict[str, float], bool, bool, dict[str, Any]]:
        """What :meth:`decision` returns, from the decision's (steps, code, info) (see :meth:`finish`)."""
        renv._inner_obs = renv.inner._obs32.copy()
        sums = dict(zip(RESIDUAL_TERMS, self._sums.tolist(), strict=True))
        if rec is not None:
            series = record_series(rec[:k], renv.inner.n_arms)
            series["reward"] /= renv.steps_per_decision
            trace.update(series)
        return sums, code in (TERMINATED, DIVERGED), code == TRUNCATED, info

    def batch_items(self, env: CoopImpedanceEnv, base: Array, weights: Array, effort_action: Array) -> tuple:
        """The buffers :func:`run_batch` passes to :func:`run_steps` for ``env`` (the arguments of
        :meth:`run`'s call that are arrays; the noise is this loop's copy ``_batch_noise``)."""
        _fn, st, prm, mod, tau = self.controller.kernel_args()
        noise = self._zero_noise if not env._white_noise else self._batch_noise
        return (env._ii, env._pp, env._views, env._backup, env._table, noise, env._h, env._obs32, env._act,
                env._info_buf, env._work, st, prm, *self._cascade_args, mod, tau, self.ctrl_scale, base,
                self._residual, self._wrench, env.action_scale, self._jacobians, self._action, weights, effort_action,
                self._sums, self._clipped, env._measured, env._delay_buffer, self._delay_pos)


# Columns of FusedBatch's per-env integer row (run_batch's ``ints``).
B_ACTIVE, B_MODEL, B_DATA, B_ROW, B_NOISE, B_KIND, B_MODE, B_N, B_DONE, B_MAX = range(10)


@njit(cache=True)
def run_batch(step_addr: int, envs: Any, ints: np.ndarray, out: np.ndarray, rec: np.ndarray,
              states: np.ndarray) -> None:
    """:func:`run_steps` for every env i with ``ints[i, B_ACTIVE]``, in one compiled call: ``envs[i]`` its
    buffers (:meth:`FusedLoop.batch_items`, a Numba typed List), ``ints[i]`` its mjModel* and mjData*,
    reference row, white-noise flag, controller, residual mode, steps, steps done and episode length (the
    B_* columns); ``out[i]``
    gets (steps taken, code). No records (``rec``, ``states``: the placeholders)."""
    for i in range(len(envs)):
        r = ints[i]
        if r[B_ACTIVE] == 0:
            continue
        e = envs[i]
        no = r[B_ACTIVE] == 0  # a run-time False: a literal would type (and compile) run_steps a second time
        k, code = run_steps(step_addr, r[B_MODEL], r[B_DATA], e[0], e[1], e[2], e[3], e[4], r[B_ROW], e[5],
                            r[B_NOISE] != 0, e[6], e[7], e[8], e[9], e[10], r[B_KIND], e[11], e[12], e[13], e[14],
                            e[15], e[16], e[17], e[18], e[19], r[B_MODE], e[20], e[21], e[22], e[23], e[24], e[25],
                            e[26], r[B_N], r[B_DONE], r[B_MAX], rec, no, e[27], e[28], e[29], e[30], states, no)
        out[i, 0] = k
        out[i, 1] = code


@njit(cache=True)
def _new_list(items: tuple, size: int) -> Any:
    """A typed List of ``size`` copies of ``items``, built in compiled (cached) code: typed List methods
    called from Python would compile for this item type in every process."""
    out = List()
    for _ in range(size):
        out.append(items)
    return out


@njit(cache=True)
def _set_item(lst: Any, i: int, items: tuple) -> None:
    lst[i] = items


for _fn in (run_batch, _new_list, _set_item):
    cache_depends_on(_fn, core, mjcall, kernel, chain, linalg, nullspace, ideal_kernel)


class FusedBatch:
    """Steps of several envs, each with its :class:`FusedLoop`, in one compiled call (:func:`run_batch`,
    which calls :func:`run_steps`, the function of :meth:`FusedLoop.run`, per env): the same steps, sums
    and infos as :meth:`FusedLoop.run` per env, bit for bit (tests/test_vector_env.py), because the
    Python halves before and after (:meth:`FusedLoop.prepare`, :meth:`FusedLoop.finish`) are the same.

    The envs' buffers are kept in a Numba typed List, an entry replaced only when one of its arrays is
    no longer the same object (a reset or a new plant rebinds some); the List is built and written in
    compiled (cached) functions."""

    def __init__(self, size: int) -> None:
        self._list: Any = None
        self._items: list[tuple | None] = [None] * size
        self._ints = np.zeros((size, B_MAX + 1), dtype=np.int64)
        self._out = np.zeros((size, 2), dtype=np.int64)
        self._no_record = np.zeros((1, 1))

    def _set(self, i: int, items: tuple) -> None:
        if self._list is None:
            self._list = _new_list(items, len(self._items))
            self._items = [items] * len(self._items)
        old = self._items[i]
        if old is not items and (old is None or any(a is not b for a, b in zip(items, old, strict=True))):
            _set_item(self._list, i, items)
        self._items[i] = items

    def run(self, jobs: list[tuple | None]) -> list[tuple[int, int, dict[str, Any]] | None]:
        """Job i (or None: skipped) = (loop, env, n, base, residual, wrench, weights, effort_action) as
        :meth:`FusedLoop.run` takes them (no records); returns its (steps, code, info), None for a skipped
        one."""
        ints = self._ints
        ints[:, B_ACTIVE] = 0
        pre: list[tuple[Any, Array] | None] = [None] * len(jobs)
        for i, job in enumerate(jobs):
            if job is None:
                continue
            loop, env, n, base, residual, wrench, weights, effort = job
            state, noise, mode = loop.prepare(env, n, residual, wrench)
            if env._white_noise:
                loop._batch_noise[:n] = noise
            self._set(i, loop.batch_items(env, base, weights, effort))
            ph = env.physics
            ints[i] = (1, ph.model._address, ph.data._address, env._row, env._white_noise, loop._kind, mode, n,
                       env._steps, env._max_steps)
            pre[i] = (state, noise)
        if not any(p is not None for p in pre):
            return [None] * len(jobs)
        run_batch(mj_step_address(), self._list, ints, self._out, self._no_record, self._no_record)
        results: list[tuple[int, int, dict[str, Any]] | None] = []
        for i, job in enumerate(jobs):
            p = pre[i]
            if job is None or p is None:
                results.append(None)
                continue
            loop, env, n, _base, _residual, _wrench, weights, effort = job
            k, code = int(self._out[i, 0]), int(self._out[i, 1])
            results.append(loop.finish(env, n, k, code, p[0], p[1], weights, effort, None, None))
        return results
