"""The physics layer: MuJoCo model and data of a scene, with named accessors (dm_control style).

It knows nothing of tasks, rewards or Gymnasium. Conventions (spec system.md): world axes; wrench
h_i = [force N; moment N m] that end-effector i exerts on the object at its grasp point; the wall
force f_ext is the force the object exerts on the wall (what a load cell in the wall measures);
the object's twist is [linear m/s; angular rad/s], both in world axes.
"""

from __future__ import annotations

import functools
import math
import warnings

import mujoco
import numpy as np
from numpy.typing import NDArray

from coop_envs import core
from coop_envs.geometry import orientation_error
from coop_envs.mjwarnings import DIVERGENCE_WARNING_TYPES
from coop_envs.params import SceneParams, WallParams
from coop_envs.scene import arm_joint_names, build_mjcf
from coop_envs.settle import CompiledHold

Array = NDArray[np.float64]



_STRUCTURE = ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nsite", "neq", "nsensor", "nsensordata", "nnames")


@functools.cache
def _array_fields() -> tuple[str, ...]:
    """Names of MjModel's array fields (the same for every model of this MuJoCo version)."""
    probe = mujoco.MjModel.from_xml_string("<mujoco/>")
    return tuple(n for n in dir(probe) if not n.startswith("_") and isinstance(getattr(probe, n), np.ndarray))


def wall_force(wall: WallParams, z: float, z_dot: float, radius: float) -> float:
    """Normal force (N, along +z) the sphere exerts on the wall (thesis eq. 5.8), never pulling.

    Penetration d = z + radius - z_env (m); linear: S d + B d_dot; Hunt-Crossley: S d^n (1 + lambda d_dot).
    """
    d = z + radius - wall.position
    if d <= 0.0 or not wall.enabled:
        return 0.0
    if wall.model == "linear":
        f = wall.stiffness * d + wall.damping * z_dot
    else:
        f = wall.stiffness * d**wall.hc_exponent * (1.0 + wall.hc_lambda * z_dot)
    return max(f, 0.0)


class CoopPhysics:
    """MuJoCo model + data of one scene; per-arm joint, sensor and site indices by name."""

    def __init__(self, scene: SceneParams, object_position: Array, object_rotation: Array) -> None:
        self.scene = scene
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(scene, object_position, object_rotation))
        self.data = mujoco.MjData(self.model)
        m = self.model
        n = scene.n_arms
        self.n_arms = n
        self.ideal = scene.arm_model == "ideal"
        self.object_body = m.body("object").id
        obj_joint = m.joint("object")
        self.object_qpos = slice(obj_joint.qposadr[0], obj_joint.qposadr[0] + 7)
        self.object_dof = slice(obj_joint.dofadr[0], obj_joint.dofadr[0] + 6)
        if self.ideal:
            self.ee_bodies = np.array([m.body(f"arm{i}_ee").id for i in range(n)])
            self.arm_qpos = np.zeros((n, 0), dtype=int)
            self.arm_dof = np.zeros((n, 0), dtype=int)
        else:
            names = [[f"arm{i}_{j}" for j in arm_joint_names(scene.arm_model)] for i in range(n)]
            self.arm_qpos = np.array([[m.joint(nm).qposadr[0] for nm in row] for row in names])
            self.arm_dof = np.array([[m.joint(nm).dofadr[0] for nm in row] for row in names])
        self.arm_sites = np.array([m.site(f"arm{i}_grasp").id for i in range(n)])
        self.object_sites = np.array([m.site(f"object_grasp{i}").id for i in range(n)])
        self.force_adr = np.array([m.sensor(f"arm{i}_force").adr[0] for i in range(n)])
        self.torque_adr = np.array([m.sensor(f"arm{i}_torque").adr[0] for i in range(n)])
        # sensordata indices of [force xyz, torque xyz] per arm, shape (n, 2, 3)
        self._ft_index = np.stack([self.force_adr, self.torque_adr], axis=1)[:, :, None] + np.arange(3)
        self.ft_index = np.ascontiguousarray(self._ft_index.reshape(n, 6), dtype=np.int64)
        self.weld_ids = np.array([m.equality(f"grasp{i}").id for i in range(n)])
        self._qpos_backup = np.zeros(m.nq)
        self._qvel_backup = np.zeros(m.nv)
        self._warn_backup = np.zeros(len(DIVERGENCE_WARNING_TYPES), dtype=np.int64)
        self._wall_force = 0.0
        self._wrenches = np.zeros((n, 6))
        self._rot9 = np.zeros(9)

    def set_scene(self, scene: SceneParams, object_position: Array, object_rotation: Array) -> None:
        """Change the plant's parameters in place: the model of ``scene`` (same arms, joints, welds and
        sensors; other masses, inertias, joint damping/friction, geometry, actuator gains, wall) is
        compiled and its arrays copied into this MjModel, so MjData and every view of it stay valid.

        Raises ValueError if the scene's model differs in structure (sizes).
        """
        new = mujoco.MjModel.from_xml_string(build_mjcf(scene, object_position, object_rotation))
        m = self.model
        for size in _STRUCTURE:
            if getattr(new, size) != getattr(m, size):
                expected, got = getattr(m, size), getattr(new, size)
                raise ValueError(f"set_scene: expected a model with {size} = {expected}, got {got}")
        for name in _array_fields():
            getattr(m, name)[...] = getattr(new, name)
        for name in ("meaninertia", "meanmass", "meansize", "extent", "center"):
            setattr(m.stat, name, getattr(new.stat, name))
        self.scene = scene

    def __getstate__(self) -> dict[str, object]:
        """The physics without the settle's compiled fast path, which holds this MjData's address and views
        of its arrays (a copy builds its own at its first fast settle)."""
        state = dict(self.__dict__)
        state.pop("_fast_hold", None)
        return state

    # --- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Default state, warning counters cleared."""
        mujoco.mj_resetData(self.model, self.data)

    def set_state(self, q_arms: Array | None, object_position: Array, object_quat: Array) -> None:
        """Arm joint angles (n, nj) (ignored for ideal arms), object pose; zero velocities; forward()."""
        d = self.data
        d.qvel[:] = 0.0
        if q_arms is not None and not self.ideal:
            d.qpos[self.arm_qpos] = q_arms
        d.qpos[self.object_qpos] = np.concatenate([object_position, object_quat])
        mujoco.mj_forward(self.model, d)

    def hold_static(self, wrenches: Array) -> None:
        """Hold the current resting state in static equilibrium: actuator commands such that every EE
        exerts ``wrenches`` (n, 6) [N; N m, world, at the grasp] on the object, then mj_forward so
        that the sensors read that state.

        Philips arms: tau_i = g_i(q) + J_i^T h_i (MuJoCo's bias forces at zero velocity and grasp-site
        Jacobian, i.e. the plant's own model), divided by the actuator gear. Ideal EEs: the applied
        wrench h_i - m_i g. Velocities must be zero (call after set_state).
        """
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)  # qfrc_bias = gravity at zero velocity; site Jacobians at q
        if self.ideal:
            self._hold_ideal(wrenches)
        else:
            jac = np.zeros((6, m.nv))
            tau = np.zeros(m.nu)
            nj = self.arm_dof.shape[1]
            for i, site in enumerate(self.arm_sites):
                mujoco.mj_jacSite(m, d, jac[:3], jac[3:], site)
                dof = self.arm_dof[i]
                tau[nj * i : nj * i + nj] = d.qfrc_bias[dof] + jac[:, dof].T @ wrenches[i]
            d.ctrl[:] = tau / m.actuator_gear[:, 0]
        mujoco.mj_forward(m, d)

    def _hold_ideal(self, wrenches: Array) -> None:
        """The ideal EEs' applied wrenches h_i - m_i g (:meth:`hold_static`)."""
        m, d = self.model, self.data
        d.xfrc_applied[self.ee_bodies] = wrenches
        d.xfrc_applied[self.ee_bodies, :3] -= m.body_subtreemass[self.ee_bodies, None] * m.opt.gravity

    def settle(self, wrenches: Array, tol: float = 1e-10, accept: float = 1e-6, max_iter: int = 1000,
               fast: bool = True) -> int:
        """Relax the held state into the rest state of the soft welds, returning the iterations used.

        Under :meth:`hold_static`'s commands, unstrained welds do not hold the object at rest: a soft
        MuJoCo constraint with zero residual delivers only part of the holding force, so the object
        accelerates at t = 0 until the welds have deformed. This moves every body quasi-statically
        (a position step h^2 q_dd from rest, velocities kept zero, holding commands re-evaluated at the
        new configuration) until max |q_dd| < ``tol`` (m/s^2, rad/s^2), or until it has stopped
        decreasing (50 iterations without a new minimum) below ``accept``, which is as far as MuJoCo's
        solver tolerance lets it go; then it leaves the state at rest with the sensors of that state
        (mj_forward). Time is unchanged. The pseudo-step h is half the welds' time constant tau
        (MuJoCo's constraint stiffness is about 1/tau^2, whatever the mass), so each iteration shrinks
        the welds' residual by about 1 - (h/tau)^2 = 3/4, independently of dt; a redundant arm's
        self-motion (no weld restrains it) converges more slowly (Panda: about 200 iterations). If
        max |q_dd| is still above ``accept`` after ``max_iter`` iterations it warns, naming it.

        ``fast=False`` is the reference: every iteration is :meth:`hold_static` (two mj_forward calls).
        ``fast=True`` evaluates the iterations with :class:`coop_envs.settle.CompiledHold` (MuJoCo's
        partial pipeline, compiled) and ends with one mj_forward, which recomputes the last iteration's
        state from the same inputs: the same MjData bit for bit and the same iteration count
        (tests/test_settle.py). A reset of the default residual env took 7.3-7.7 ms of CPU with the
        reference settle and takes 3.0-3.5 ms with the fast one (``coop-envs bench``, docs/benchmarks.md).
        Where MuJoCo cannot be called from compiled code (:func:`coop_envs.mjcall.mj_step_address`) it
        is the reference.
        """
        m, d = self.model, self.data
        hold = self._fast_hold if fast else None
        qacc, qpos, qvel = d.qacc, d.qpos, d.qvel
        step = np.zeros(m.nv)
        tau = max(float(m.eq_solref[self.weld_ids, 0].min()), 2.0 * m.opt.timestep)  # MuJoCo's refsafe clamp
        h = 0.5 * tau
        best, best_k = math.inf, 0
        if hold is not None:
            if self.ideal:
                self._hold_ideal(wrenches)  # the same applied wrenches at every q
            hold.start(wrenches)
        for k in range(max_iter):
            if hold is None:
                self.hold_static(wrenches)
                res = float(np.abs(qacc).max())
            else:
                res = hold.accelerations()
            if res < best:
                best, best_k = res, k
            done = res < tol or (best < accept and k - best_k >= 50)
            if hold is not None and (done or k == max_iter - 1):
                mujoco.mj_forward(m, d)  # hold_static's closing mj_forward: the sensors of this state
            if done:
                return k
            if hold is None:
                np.multiply(qacc, h, out=step)
                mujoco.mj_integratePos(m, qpos, step, h)
                qvel[:] = 0.0
            else:
                hold.advance(h, k < max_iter - 1)
        if res >= accept:
            warnings.warn(f"settle: expected max |q_dd| < {accept:g} within {max_iter} iterations, got {res:.3g}; "
                          "the reset state is not fully at rest", stacklevel=2)
        return max_iter

    @functools.cached_property
    def _fast_hold(self) -> CompiledHold | None:
        """The settle's compiled fast path for this physics (built at the first fast settle), None where
        it is unavailable."""
        return CompiledHold.of(self)

    def set_ideal_ee_poses(self, positions: Array, quats: Array) -> None:
        """Place the ideal end-effector bodies (free joints) at given world poses."""
        for i, b in enumerate(self.ee_bodies):
            adr = self.model.jnt_qposadr[self.model.body_jntadr[b]]
            self.data.qpos[adr : adr + 3] = positions[i]
            self.data.qpos[adr + 3 : adr + 7] = quats[i]
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.data.time)

    # --- stepping --------------------------------------------------------------------------------
    def step(self, command: Array, disturbance: Array | None = None) -> bool:
        """Advance one physics step; return True (state restored to before the step) if it diverged.

        ``command``: joint torques (N m) of all arms, shape (6n,), for Philips arms; for ideal arms
        the wrench (N, N m, world, at the EE) applied to each EE body, shape (6n,).
        ``disturbance``: wrench (N, N m, world) on the object's centre, shape (6,).
        """
        m, d = self.model, self.data
        z, z_dot = d.qpos[self.object_qpos.start + 2], d.qvel[self.object_dof.start + 2]
        self._wall_force = wall_force(self.scene.wall, float(z), float(z_dot), self.scene.object.radius)
        xfrc = d.xfrc_applied
        xfrc[self.object_body] = 0.0 if disturbance is None else disturbance
        xfrc[self.object_body, 2] -= self._wall_force
        if self.ideal:
            xfrc[self.ee_bodies] = command.reshape(self.n_arms, 6)
        else:
            d.ctrl[:] = command
        self._qpos_backup[:] = d.qpos
        self._qvel_backup[:] = d.qvel
        before = [d.warning[w].number for w in DIVERGENCE_WARNING_TYPES]
        t = d.time
        mujoco.mj_step(m, d)
        after = [d.warning[w].number for w in DIVERGENCE_WARNING_TYPES]
        if after != before or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            self.restore(t)
            return True
        return False

    def restore(self, time: float) -> None:
        """Put back the state saved before the last step (after a divergence) at ``time`` (s); forward()."""
        d = self.data
        d.qpos[:] = self._qpos_backup
        d.qvel[:] = self._qvel_backup
        d.time = time
        mujoco.mj_forward(self.model, d)

    def views(self) -> tuple[NDArray[np.float64], ...]:
        """MjData's arrays the compiled core works on (numpy views, valid for this MjData's life):
        qpos, qvel, xfrc_applied, ctrl, sensordata, site_xpos, site_xmat, xpos, xquat, xmat and the
        warning counters (int32)."""
        d = self.data
        return (d.qpos, d.qvel, d.xfrc_applied, d.ctrl, d.sensordata, d.site_xpos, d.site_xmat, d.xpos, d.xquat,
                d.xmat, d.warning.number)

    def backups(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """The buffers the state is saved into before a step: qpos, qvel, divergence warning counters."""
        return self._qpos_backup, self._qvel_backup, self._warn_backup

    # --- measurements ----------------------------------------------------------------------------
    def arm_q(self) -> Array:
        """Joint angles (rad), shape (n, nj)."""
        return self.data.qpos[self.arm_qpos]

    def arm_qd(self) -> Array:
        """Joint velocities (rad/s), shape (n, nj)."""
        return self.data.qvel[self.arm_dof]

    def ee_wrenches(self) -> Array:
        """h_i from the force/torque sensors (wrench EE i exerts on the object, world, at the grasp).

        The sensors give the force and torque the hand exerts on the sensor body, in site axes; the
        sensor body's mass is negligible, so this is the wrench passed on through the weld.
        """
        d = self.data
        core.ee_wrenches_into(d.sensordata, d.site_xmat, self.ft_index, self.arm_sites, self._wrenches.reshape(-1))
        return self._wrenches

    def weld_wrenches(self) -> Array:
        """h_i from the weld constraints' forces (for cross-checking the sensors), shape (n, 6).

        The generalised constraint force each weld applies to the object's free joint, converted
        to a wrench at the grasp point in world axes.
        """
        m, d = self.model, self.data
        out = np.zeros((self.n_arms, 6))
        rot_o = d.xmat[self.object_body].reshape(3, 3)
        p_o = d.xpos[self.object_body]
        for i, eq in enumerate(self.weld_ids):
            rows = np.flatnonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id == eq))
            jac = d.efc_J.reshape(d.nefc, m.nv)[rows][:, self.object_dof]
            gen = jac.T @ d.efc_force[rows]
            force = gen[:3]
            moment_o = rot_o @ gen[3:]  # free joint: angular dofs in the body frame
            r = d.site_xpos[self.arm_sites[i]] - p_o
            out[i, :3] = force
            out[i, 3:] = moment_o - np.cross(r, force)
        return out

    def wall_force(self) -> Array:
        """Force the object exerts on the wall (N, world), from the current state."""
        z = self.data.qpos[self.object_qpos.start + 2]
        z_dot = self.data.qvel[self.object_dof.start + 2]
        return np.array([0.0, 0.0, wall_force(self.scene.wall, float(z), float(z_dot), self.scene.object.radius)])

    def object_position(self) -> Array:
        """Object centre (m, world)."""
        return self.data.qpos[self.object_qpos.start : self.object_qpos.start + 3]

    def object_quat(self) -> Array:
        """Object orientation, unit quaternion [w, x, y, z]."""
        return self.data.qpos[self.object_qpos.start + 3 : self.object_qpos.stop]

    def object_rotation(self) -> Array:
        """Object rotation matrix (body to world), from qpos: the same instant as object_position().

        (After mj_step, qpos is at t_k+1 while xmat, xpos and the sensors are still at t_k.)
        """
        core.quat_to_matrix_into(self.object_quat(), self._rot9)
        return self._rot9.reshape(3, 3)

    def object_position_at_sensors(self) -> Array:
        """Object centre (m, world) at the instant of the sensor readings and site positions (xpos)."""
        return self.data.xpos[self.object_body]

    def object_twist(self) -> Array:
        """Object twist [v (m/s); w (rad/s)], both world axes."""
        v = self.data.qvel[self.object_dof]
        return np.concatenate([v[:3], self.object_rotation() @ v[3:]])

    def grasp_points(self) -> Array:
        """World positions (m) of the arms' grasp sites, shape (n, 3)."""
        return self.data.site_xpos[self.arm_sites]

    def grasp_drift(self) -> Array:
        """Weld violation per arm: [position m, orientation rad], shape (n, 2)."""
        d = self.data
        out = np.empty((self.n_arms, 2))
        a, b = self.arm_sites, self.object_sites
        out[:, 0] = np.linalg.norm(d.site_xpos[a] - d.site_xpos[b], axis=1)
        e = orientation_error(d.site_xmat[a].reshape(-1, 3, 3), d.site_xmat[b].reshape(-1, 3, 3))
        out[:, 1] = np.linalg.norm(e, axis=1)
        return out
