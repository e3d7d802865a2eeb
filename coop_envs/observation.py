"""What CoopImpedance-v0 observes and reports: the observation layout (names, slices), its assembly on
the reference (Python) path, the measurement delay and motion-capture noise of both paths, and the
info dict. Functions of the env (``coop_envs.env.CoopImpedanceEnv``), which calls them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from coop_envs import core, mjwarnings
from coop_envs.geometry import (
    matrix_to_quat,
    quat_to_matrix,
    rotvec_to_matrix,
)
from coop_envs.robots import joint_count
from coop_envs.scenarios import References
from coop_envs.task import (
    REWARD_TERMS,
    pose_errors,
    reward_terms,
)

if TYPE_CHECKING:
    from coop_envs.env import CoopImpedanceEnv

Array = NDArray[np.float64]


# The observation parts a real set-up measures (delayed by SensorNoise.delay_steps); the rest are commands.
MEASURED_PARTS = (
    "q",
    "qd",
    "ee_pos",
    "ee_quat",
    "ee_twist",
    "wrench",
    "object_pos",
    "object_quat",
    "object_vel",
    "object_angvel",
    "contact_force",
)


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


def observe(env: CoopImpedanceEnv, h: Array, f_ext: Array) -> NDArray[np.float32]:
    ph, refs, lay, obs = env.physics, env._refs, env.obs_layout.slices, env._obs
    rng = env.np_random
    noise = env.sensor_noise
    env.reference.evaluate(ph.time, refs)
    if ph.ideal:
        d = ph.data
        for i, b in enumerate(ph.ee_bodies):
            jnt = ph.model.body_jntadr[b]
            v = d.qvel[ph.model.jnt_dofadr[jnt] : ph.model.jnt_dofadr[jnt] + 6]
            if env.same_instant_ee:  # qpos's instant, as the object's pose and twist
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
    wrench = h + env._bias
    if noise.force_std > 0 or noise.torque_std > 0:
        std = np.tile(np.array([noise.force_std] * 3 + [noise.torque_std] * 3), env.n_arms)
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
    if env.sensor_noise.delay_steps:
        delay_measured(env, obs)
    return obs.astype(np.float32)


def delay_measured(env: CoopImpedanceEnv, obs: NDArray[Any]) -> None:
    """Replace the measured parts of ``obs`` by those of ``delay_steps`` observations ago (in place).

    A ring buffer of the last ``delay_steps`` measured vectors; at reset (step 0) it is filled
    with the current one, so the first observations repeat the reset state.
    """
    current = obs[env._measured]
    buf = env._delay_buffer
    if env._steps == 0:
        buf[:] = current
        env._delay_pos = 0
    k = env._delay_pos
    obs[env._measured] = buf[k]
    buf[k] = current
    env._delay_pos = (k + 1) % len(buf)


def mocap_noise(env: CoopImpedanceEnv) -> None:
    """Motion-capture noise on the observed object pose (drawn after the wrench noise, as the reference)."""
    if env._mocap_noise:
        ph, rng, noise = env.physics, env.np_random, env.sensor_noise
        lay = env.obs_layout.slices
        pos = ph.object_position() + rng.normal(0.0, noise.mocap_position_std, 3)
        rot = rotvec_to_matrix(rng.normal(0.0, noise.mocap_rotation_std, 3)) @ quat_to_matrix(ph.object_quat())
        env._obs32[lay["object_pos"]] = pos
        env._obs32[lay["object_quat"]] = matrix_to_quat(rot)


def info_fast(env: CoopImpedanceEnv, clipped: int, diverged: bool) -> dict[str, Any]:
    """The info dict of the reference path (same keys and values) from the core's info buffer."""
    b = env._info_buf.copy()  # the dict's arrays are views into this private copy
    v = b[: core.K_VECTORS].tolist()
    n6 = 6 * env.n_arms
    k = core.K_VECTORS
    env._reward = v[core.K_REWARD]
    info = {
        "reward_terms": dict(zip(REWARD_TERMS, v[core.K_TERMS : core.K_TERMS + 4], strict=True)),
        "internal_wrench": b[k : k + n6],
        "internal_wrench_desired": b[k + n6 : k + 2 * n6],
        "contact_force": b[k + 2 * n6 + 3 : k + 2 * n6 + 6],
        "contact_force_commanded": b[k + 2 * n6 : k + 2 * n6 + 3],
        "position_error": v[core.K_POS_ERR],
        "rotation_error": v[core.K_ROT_ERR],
        "grasp_drift_position": v[core.K_DRIFT_POS],
        "grasp_drift_rotation": v[core.K_DRIFT_ROT],
        "torque": b[k + 2 * n6 + 6 :],
        "action_clipped": clipped,
        "diverged": diverged,
        "time": env.physics.time,
    }
    if env.all_internal_wrench_definitions:
        info["internal_wrench_definitions"] = env.internal_wrench_definitions(info["torque"])
    return info


def info_reference(
    env: CoopImpedanceEnv, action: Array, clipped: int, diverged: bool, h: Array, f_ext: Array
) -> dict[str, Any]:
    ph, refs = env.physics, env._refs
    h_i = env.true_internal_wrench(h)
    pos_err, rot_err = pose_errors(ph.object_position(), ph.object_rotation(), refs.p, refs.R)
    terms = reward_terms(env.reward_weights, h_i, env._h_int_sensors, f_ext, refs.f_contact, pos_err, rot_err, action)
    drift = ph.grasp_drift()
    return {
        "reward_terms": terms,
        "internal_wrench": h_i,
        "internal_wrench_desired": env._h_int_sensors.copy(),
        "contact_force": f_ext,
        "contact_force_commanded": refs.f_contact.copy(),
        "position_error": pos_err,
        "rotation_error": rot_err,
        "grasp_drift_position": float(drift[:, 0].max()),
        "grasp_drift_rotation": float(drift[:, 1].max()),
        "torque": action * env.action_scale,
        "action_clipped": clipped,
        "diverged": diverged,
        "time": ph.time,
    } | (
        {"internal_wrench_definitions": env.internal_wrench_definitions(action * env.action_scale)}
        if env.all_internal_wrench_definitions
        else {}
    )


def current_references(env: CoopImpedanceEnv) -> References:
    """The scenario's references at the current time (read-only use; refilled every step)."""
    if env.fast:
        row, n = env._table[env._row], env.n_arms
        h = core.T_H + 6 * n
        active = env.reference.contact_active(env.physics.time)
        return References(
            row[0:3],
            row[3:12].reshape(3, 3),
            row[12:15],
            row[15:18],
            row[18:21],
            row[21:24],
            row[24:h],
            row[h : h + 3],
            row[h + 3 : h + 9],
            active,
        )
    return env._refs


def reset_info(info: dict[str, Any]) -> dict[str, Any]:
    """``reset``'s info: ``step``'s keys, the episode not ending (``termination_reason`` "") and the
    MuJoCo warnings raised while placing the arms."""
    info["termination_reason"] = ""
    info["mujoco_warnings"] = mjwarnings.take()
    return info
