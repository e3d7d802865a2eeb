"""The thesis's cascade controller (spec controllers.md §1-3) and its policy wrapper.

Loops, outermost first, each switchable off (then it passes its input through):

1. object impedance (T5.1/T5.14): commanded object trajectory x_oc -> desired x_od;
2. internal-force impedance per arm (T3.33-T3.39, tuned by T4.14-T4.17): desired EE trajectory
   x_id (from x_od through the rigid grasp) -> reference x_ir, so that the internal wrench
   (T3.43, from the measured wrenches) tracks its desired value;
3. task-space inverse dynamics per arm (T3.18, T3.19): x_ir -> joint torques.

The controller sees only the observation (see coop_envs.env.observation_layout) and its own
Pinocchio model of the arms (CascadeConfig.arm, possibly different from the plant). The grasp
(r_i^o, R_i^o) is read once per episode from the first observation: FK of its model and the
motion-capture object pose. The object's dynamics are not used. Units: SI, world axes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.config import CascadeConfig
from coop_envs.arm_model import ArmModel
from coop_envs.env import ObservationLayout, observation_layout
from coop_envs.errors import ConfigError
from coop_envs.geometry import (
    cross,
    grasp_matrix,
    orientation_error,
    orientation_error_jacobian,
    orientation_error_jacobian_dot,
    quat_to_matrix,
    rotvec_to_matrix,
)

Array = NDArray[np.float64]


def impedance_tuning(d: Array, s0: Array, b0: Array, scale: float) -> tuple[Array, Array, Array]:
    """T4.14-T4.17: D = Q Q^T (Cholesky), S = Q S_0 Q^T, B = 2 Q B_0 S_0^(1/2) Q^T, all x ``scale``."""
    q = np.linalg.cholesky(d)
    s = q @ np.diag(s0) @ q.T
    b = 2.0 * q @ np.diag(b0 * np.sqrt(s0)) @ q.T
    return scale * d, scale * s, scale * b


class _Frame:
    """A trajectory point (position m, rotation, velocity m/s, angular velocity rad/s, accelerations)."""

    __slots__ = ("R", "a", "dw", "p", "v", "w")

    def __init__(self) -> None:
        self.p, self.v, self.a = np.zeros(3), np.zeros(3), np.zeros(3)
        self.R = np.eye(3)
        self.w, self.dw = np.zeros(3), np.zeros(3)

    def set(self, p: Array, r: Array, v: Array, w: Array, a: Array, dw: Array) -> None:
        self.p[:], self.R[:], self.v[:], self.w[:], self.a[:], self.dw[:] = p, r, v, w, a, dw

    def integrate(self, dt: float) -> None:
        """Semi-implicit Euler with the exponential map for the rotation."""
        self.v += dt * self.a
        self.w += dt * self.dw
        self.p += dt * self.v
        self.R[:] = rotvec_to_matrix(dt * self.w) @ self.R


def _rotational_accel(l_mat: Array, l_dot: Array, w_ref: Array, w_self: Array, dw_ref: Array, e_dd: Array) -> Array:
    """Angular acceleration of frame ``self`` that gives orientation-error acceleration e_dd.

    With e = e(R_self, R_ref) and e_dot = L^T w_ref - L w_self: e_dd = L_dot^T w_ref + L^T dw_ref
    - L_dot w_self - L dw_self, solved for dw_self.
    """
    return np.linalg.solve(l_mat, l_dot.T @ w_ref + l_mat.T @ dw_ref - l_dot @ w_self - e_dd)


class CascadeController:
    """Stateful cascade controller for one env instance; ``compute(obs)`` returns joint torques (N m).

    Args:
        config: the controller config (gains, loops, its own models of arms and wall).
        n_arms: number of arms (the config's base_positions must cover them).
    """

    def __init__(self, config: CascadeConfig, n_arms: int) -> None:
        if len(config.base_positions) < n_arms:
            raise ConfigError(
                f"base_positions: expected at least {n_arms} arm bases, got {len(config.base_positions)}"
            )
        self.config = config
        self.n = n_arms
        self.layout: ObservationLayout = observation_layout(n_arms, "philips")
        g = np.asarray(config.gravity)
        self.arms = [ArmModel(config.arm, np.asarray(b), g) for b in config.base_positions[:n_arms]]
        self.kp = np.asarray(config.motion.kp)
        self.kv = np.asarray(config.motion.kv)
        self.torque_limit = np.tile(np.asarray(config.arm.torque_limit), n_arms)
        env = config.environment
        self._sel = np.asarray(env.contact_directions)
        self._s_o, self._b_o = config.s_o(), config.b_o()
        self._d_o_inv = 1.0 / np.asarray(config.object.inertia)
        self.dt = config.timestep
        fc = config.internal.filter_hz
        self._filter_alpha = 1.0 if fc == 0 else 1.0 - math.exp(-2.0 * math.pi * fc * self.dt)
        self._filter_ready = False
        # Per-episode state.
        self.obj_d = _Frame()  # x_od
        self.ee_d = [_Frame() for _ in range(n_arms)]  # x_id
        self.ee_r = [_Frame() for _ in range(n_arms)]  # x_ir
        self.grasp_r = np.zeros((n_arms, 3))  # r_i^o, object frame [m]
        self.grasp_rot = np.zeros((n_arms, 3, 3))  # R_i^o
        self.imp: list[tuple[Array, Array, Array]] = []  # (D_i^-1, B_i, S_i) per arm
        self.internal_wrench = np.zeros(6 * n_arms)  # last h_I from the measured wrenches
        self.singular_steps = 0
        self._initialised = False
        self._tau = np.zeros(6 * n_arms)
        self._r = np.zeros((n_arms, 3))

    def reset(self) -> None:
        """Forget the episode: the next ``compute`` re-reads the grasp and re-initialises the loops."""
        self._initialised = False
        self._filter_ready = False
        self.singular_steps = 0

    # --- helpers -------------------------------------------------------------------------------
    def _contact_force(self, z: float, vz: float) -> float:
        """The controller's wall model: normal force (N) at object height z, rate vz (T5.8)."""
        env = self.config.environment
        d = z + env.object_radius - env.wall_position
        return env.stiffness * d + env.damping * vz if d > 0.0 else 0.0

    def _initialise(self, q: Array, p_o: Array, r_o: Array, refs: dict[str, Array]) -> None:
        cfg = self.config
        for i, arm in enumerate(self.arms):
            self.grasp_r[i] = r_o.T @ (arm.p - p_o)
            self.grasp_rot[i] = r_o.T @ arm.R
        self.obj_d.set(refs["p"], refs["R"], refs["v"], refs["w"], refs["a"], refs["dw"])
        self._desired_ee()
        for i in range(self.n):
            d = self.ee_d[i]
            self.ee_r[i].set(d.p, d.R, d.v, d.w, d.a, d.dw)
        ic = cfg.internal
        self.imp = []
        for i, arm in enumerate(self.arms):
            d, s, b = impedance_tuning(arm.ee_inertia(q[i]), np.asarray(ic.s0), np.asarray(ic.b0), ic.scale)
            self.imp.append((np.linalg.inv(d), b, s))
        self._initialised = True

    def _desired_ee(self) -> None:
        """x_id from x_od through the rigid grasp (controllers.md §2)."""
        o = self.obj_d
        for i in range(self.n):
            r = o.R @ self.grasp_r[i]
            wxr = cross(o.w, r)
            self.ee_d[i].set(
                o.p + r,
                o.R @ self.grasp_rot[i],
                o.v + wxr,
                o.w,
                o.a + cross(o.dw, r) + cross(o.w, wxr),
                o.dw,
            )

    def _object_loop(self, refs: dict[str, Array], f_meas: float) -> None:
        """Object impedance: sets the accelerations of x_od (its state is integrated after use)."""
        o = self.obj_d
        if not self.config.object.enabled:
            o.set(refs["p"], refs["R"], refs["v"], refs["w"], refs["a"], refs["dw"])
            return
        l_mat = orientation_error_jacobian(o.R, refs["R"])
        l_dot = orientation_error_jacobian_dot(o.R, refs["R"], o.w, refs["w"])
        dx = np.concatenate([refs["p"] - o.p, orientation_error(o.R, refs["R"])])
        dxd = np.concatenate([refs["v"] - o.v, l_mat.T @ refs["w"] - l_mat @ o.w])
        # Contact forces along the selected directions (only z for the wall): commanded from the
        # model at x_oc (T5.11), desired from the model at x_od (T5.12) or from the load cell.
        f_c = self._contact_force(refs["p"][2], refs["v"][2])
        f_d = self._contact_force(o.p[2], o.v[2]) if self.config.object.form == "model" else f_meas
        dh = self._sel * (f_c - f_d)
        dxdd = self._d_o_inv * (dh - self._b_o * dxd - self._s_o * dx)
        o.a[:] = refs["a"] - dxdd[:3]
        o.dw[:] = _rotational_accel(l_mat, l_dot, refs["w"], o.w, refs["dw"], dxdd[3:])

    def _internal_loop(self, h_int: Array, h_int_d: Array) -> None:
        """Internal-force impedance per arm: sets the accelerations of x_ir (T3.33)."""
        for i in range(self.n):
            d, r = self.ee_d[i], self.ee_r[i]
            if not self.config.internal.enabled:
                r.set(d.p, d.R, d.v, d.w, d.a, d.dw)
                continue
            d_inv, b, s = self.imp[i]
            l_mat = orientation_error_jacobian(d.R, r.R)
            l_dot = orientation_error_jacobian_dot(d.R, r.R, d.w, r.w)
            e = np.concatenate([r.p - d.p, orientation_error(d.R, r.R)])
            ed = np.concatenate([r.v - d.v, l_mat.T @ r.w - l_mat @ d.w])
            dh = h_int_d[6 * i : 6 * i + 6] - h_int[6 * i : 6 * i + 6]
            edd = d_inv @ (dh - b @ ed - s @ e)
            r.a[:] = d.a + edd[:3]
            # e = e(R_id, R_ir): here the reference frame is x_ir and "self" is x_id with the
            # roles of L^T and L swapped; solve L^T dw_ir = e_dd - L_dot^T w_ir + L_dot w_id + L dw_id.
            r.dw[:] = np.linalg.solve(l_mat.T, edd[3:] - l_dot.T @ r.w + l_dot @ d.w + l_mat @ d.dw)

    def _motion_loop(self, i: int, h_i: Array, qd: Array) -> Array:
        """Inverse dynamics of arm i tracking x_ir (T3.18, T3.19); joint torques (N m)."""
        arm, r = self.arms[i], self.ee_r[i]
        l_mat = orientation_error_jacobian(arm.R, r.R)
        w = arm.J[3:] @ qd
        v = arm.J[:3] @ qd
        l_dot = orientation_error_jacobian_dot(arm.R, r.R, w, r.w)
        xi = orientation_error(arm.R, r.R)
        xid = l_mat.T @ r.w - l_mat @ w
        u = np.empty(6)
        u[:3] = r.a + self.kv[:3] * (r.v - v) + self.kp[:3] * (r.p - arm.p)
        u[3:] = np.linalg.solve(
            l_mat, l_mat.T @ r.dw + l_dot.T @ r.w - l_dot @ w + self.kv[3:] * xid + self.kp[3:] * xi
        )
        rhs = u - arm.Jdot_qdot
        if abs(np.linalg.det(arm.J)) >= self.config.singular_det:
            qdd = np.linalg.solve(arm.J, rhs)
        else:  # damped least squares near a singularity (no NaN, bounded joint accelerations)
            self.singular_steps += 1
            lam2 = self.config.damping_lambda**2
            qdd = arm.J.T @ np.linalg.solve(arm.J @ arm.J.T + lam2 * np.eye(6), rhs)
        return arm.nle + arm.J.T @ h_i + arm.M @ qdd

    # --- main entry ----------------------------------------------------------------------------
    def compute(self, obs: NDArray[Any]) -> Array:
        """Joint torques (N m, shape (6n,), not clipped) for one observation (float array)."""
        lay = self.layout.slices
        o = np.asarray(obs, dtype=float)
        n = self.n
        q = o[lay["q"]].reshape(n, 6)
        qd = o[lay["qd"]].reshape(n, 6)
        h = o[lay["wrench"]]
        p_o = o[lay["object_pos"]]
        r_o = quat_to_matrix(o[lay["object_quat"]] / np.linalg.norm(o[lay["object_quat"]]))
        refs = {
            "p": o[lay["ref_pos"]],
            "R": o[lay["ref_rot"]].reshape(3, 3),
            "v": o[lay["ref_vel"]],
            "w": o[lay["ref_angvel"]],
            "a": o[lay["ref_acc"]],
            "dw": o[lay["ref_angacc"]],
        }
        for i, arm in enumerate(self.arms):
            arm.update(q[i], qd[i])
        if not self._initialised:
            self._initialise(q, p_o, r_o, refs)
        self._object_loop(refs, float(o[lay["contact_force"]][2]))
        self._desired_ee()
        for i, arm in enumerate(self.arms):
            self._r[i] = arm.p - p_o
        g = grasp_matrix(self._r)
        h_int = h - g.T @ np.linalg.solve(g @ g.T, g @ h)
        if self._filter_alpha < 1.0 and self._filter_ready:
            self.internal_wrench += self._filter_alpha * (h_int - self.internal_wrench)
        else:
            self.internal_wrench[:] = h_int
            self._filter_ready = True
        self._internal_loop(self.internal_wrench, o[lay["ref_internal_wrench"]])
        for i in range(n):
            self._tau[6 * i : 6 * i + 6] = self._motion_loop(i, h[6 * i : 6 * i + 6], qd[i])
        # Advance the loop states to the next control instant.
        if self.config.object.enabled:
            self.obj_d.integrate(self.dt)
        if self.config.internal.enabled:
            for r in self.ee_r:
                r.integrate(self.dt)
        return self._tau


class CascadePolicy:
    """The cascade controller as a policy over the env's normalised action space.

    ``act(obs)`` returns torques / torque limits (not clipped: the env clips and counts it in
    ``info["action_clipped"]``); ``predict`` is SB3-compatible, takes one observation or a batch
    (one controller state per batch index, reset where ``episode_start`` is True), and clips.
    """

    def __init__(self, config: CascadeConfig, n_arms: int = 2) -> None:
        self.config = config
        self.n_arms = n_arms
        self._controllers = [CascadeController(config, n_arms)]
        self._scale = self._controllers[0].torque_limit

    @property
    def controller(self) -> CascadeController:
        """The controller of batch index 0 (the one ``act`` uses)."""
        return self._controllers[0]

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (the controller is deterministic: ``seed`` is accepted and unused)."""
        del seed
        for c in self._controllers:
            c.reset()

    def act(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        """Normalised action (torque / limit) for one observation; may exceed [-1, 1]."""
        return (self._controllers[0].compute(obs) / self._scale).astype(np.float32)

    def predict(
        self,
        observation: NDArray[Any],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3-style ``predict``: actions clipped to [-1, 1] for one observation or a batch."""
        del deterministic
        obs = np.asarray(observation)
        batch = obs[None] if obs.ndim == 1 else obs
        while len(self._controllers) < batch.shape[0]:
            self._controllers.append(CascadeController(self.config, self.n_arms))
        starts = np.zeros(batch.shape[0], bool) if episode_start is None else np.asarray(episode_start, bool)
        out = np.empty((batch.shape[0], 6 * self.n_arms), np.float32)
        for k, row in enumerate(batch):
            if starts.reshape(-1)[k] if starts.size > 1 else starts.item():
                self._controllers[k].reset()
            out[k] = np.clip(self._controllers[k].compute(row) / self._scale, -1.0, 1.0)
        return (out[0] if obs.ndim == 1 else out), state


