"""The learner's observation of CoopImpedanceResidual-v2 (-v1, -v0): its layout (:func:`residual_observation_layout`,
the scale of every part), the plant's privileged features (:func:`privileged_features`) and
:class:`ResidualObservation`, which assembles it from the plant env's observation and owns its state
(the error integrals, the identification window). Every public name here is re-exported from
:mod:`coop_envs.agents.residual_env`.
"""

from __future__ import annotations

import numpy as np
from coop_envs.agents.mismatch import PlantMismatch
from coop_envs.agents.obs_kernel import OBS_CLIP, ObservationKernel
from coop_envs.agents.residual_config import ResidualEnvConfig
from coop_envs.baselines.config import EnvironmentModel
from numpy.typing import NDArray

from coop_envs.chain import Chain
from coop_envs.env import ObservationLayout
from coop_envs.params import SceneParams

Array = NDArray[np.float64]


def per_arm(n_arms: int, force: float, moment: float) -> Array:
    """[force x3, moment x3] per arm, for ``n_arms`` arms: the scale of a wrench per arm (6N,)."""
    return np.tile([force] * 3 + [moment] * 3, n_arms)


def _const(value: float, size: int) -> Array:
    return np.full(size, value)



def _history_entry_parts(n_arms: int, n_action: int, nj: int) -> list[tuple[str, Array]]:
    """(name, per-entry scale) of one decision's identification signals in the history window."""
    return [
        ("contact_force", _const(5.0, 1)),
        ("penetration", _const(0.001, 1)),
        ("contact_force_error", _const(5.0, 1)),
        ("internal_wrench_error", per_arm(n_arms, 0.2, 0.02)),
        ("base_torque", _const(0.1, nj * n_arms)),
        ("residual", _const(1.0, n_action)),
    ]


def _observation_parts(
    n_arms: int, n_action: int, history: int, features: bool, nj: int, privileged: bool = False
) -> list[tuple[str, Array]]:
    """(name, per-entry scale) of every observation part, in order; units as in the layout's doc."""
    nq = nj * n_arms
    parts = [
        ("pose_error", _const(0.002, 3)),
        ("rotation_error", _const(0.02, 3)),
        ("velocity_error", _const(0.02, 3)),
        ("angular_velocity_error", _const(0.2, 3)),
        ("internal_wrench_error", per_arm(n_arms, 1.0, 0.1)),
        ("contact_force_error", _const(5.0, 1)),
        ("pose_error_integral", _const(0.005, 3)),
        ("rotation_error_integral", _const(0.01, 3)),
        ("internal_wrench_error_integral", per_arm(n_arms, 0.2, 0.02)),
        ("contact_force_error_integral", _const(1.0, 1)),
        ("contact_force_command", _const(5.0, 1)),
        *([("contact_phase", _const(1.0, 1))] if history or features else []),
        ("phase", _const(1.0, 1)),
        ("q", _const(np.pi, nq)),
        ("qd", _const(2.0, nq)),
        ("base_action", _const(0.1, nq)),
        ("previous_residual", _const(1.0, n_action)),
    ]
    if history:
        entry = np.concatenate([s for _, s in _history_entry_parts(n_arms, n_action, nj)])
        parts.append(("history", np.tile(entry, history)))
    if features:
        parts += [("wall_stiffness_estimate", _const(1.0, 1)), ("gravity_deficit", _const(0.1, nq))]
    if privileged:
        parts.append(("privileged", _const(1.0, privileged_size(n_arms))))
    return parts


PRIVILEGED_SCALES = (1.0, 1.0, 0.1, 0.05, 0.005, 0.1, 1.0)
"""Scales of the scalar privileged features: log2 wall-stiffness ratio, relative object-mass error,
link-mass factor - 1, joint damping (N m s/rad), Coulomb friction (N m), mean actuator gain - 1,
sensor delay (physics steps); then the F/T bias per arm / [0.1 N; 0.01 N m] and the grasp offset
per arm / 2 mm."""


def privileged_size(n_arms: int) -> int:
    """Entries of the ``privileged`` observation part for N arms: 7 + 6N + 3N."""
    return len(PRIVILEGED_SCALES) + 9 * n_arms


def privileged_features(plant: PlantMismatch, nominal: SceneParams, bias: Array) -> Array:
    """The plant's parameters, relative to the nominal plant ``nominal`` and scaled to about 1
    (:data:`PRIVILEGED_SCALES`): what an asymmetric critic sees and the actor never does.

    ``bias`` (6N,): the F/T bias of this episode (fixed and randomly drawn, N and N m, the plant env's).
    Zero on the nominal plant."""
    n = nominal.n_arms
    wall = plant.wall_stiffness if plant.wall_stiffness is not None else nominal.wall.stiffness
    mass = plant.object_mass if plant.object_mass is not None else nominal.object.mass
    gains = np.asarray(plant.actuator_gain if plant.actuator_gain else (1.0,), dtype=float)
    offset = np.asarray(plant.grasp_offset, dtype=float).ravel() if plant.grasp_offset else np.zeros(3 * n)
    delay = plant.plant_sensor_noise().delay_steps
    raw = (np.log2(wall / nominal.wall.stiffness), mass / nominal.object.mass - 1.0, plant.link_mass_factor - 1.0,
           plant.joint_damping, plant.joint_frictionloss, float(gains.mean()) - 1.0, float(delay))
    return np.concatenate([np.asarray(raw) / PRIVILEGED_SCALES, bias / per_arm(n, 0.1, 0.01), offset / 0.002])


# The parts integrated over the episode (sampled at the decisions), and what they integrate.
_INTEGRALS = {
    "pose_error_integral": "pose_error",
    "rotation_error_integral": "rotation_error",
    "internal_wrench_error_integral": "internal_wrench_error",
    "contact_force_error_integral": "contact_force_error",
}


def residual_observation_layout(
    n_arms: int, n_action: int | None = None, history: int = 0, features: bool = False, nj: int = 6,
    privileged: bool = False,
) -> ObservationLayout:
    """The learner's observation, in order; world axes; every entry is its value divided by its
    scale, then clipped to [-10, 10] (sizes for N arms of nj joints and an action of size A, by
    default the joint-torque action's nj N):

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
    ``contact_phase``                         1       1 once contact is commanded (f_c > 0), else 0
    ``phase``                                 1       t / scenario duration
    ``q``, ``qd``                             njN     joint angles / pi rad, velocities / 2 rad/s
    ``base_action``                           njN     the base controller's next normalised action / 0.1
    ``previous_residual``                     A       the last action, in [-1, 1]
    ``history``                               k E     the last k decisions (oldest first) of the
                                                      E = 3 + 6N + njN + A signals below
    ``wall_stiffness_estimate``               1       f / (S_env,model d) when d > 0.1 mm, else 0
    ``gravity_deficit``                       njN     (tau_base - g_model(q)) / torque limit / 0.1
    ``privileged``                            7 + 9N  the plant's parameters (privileged_features):
                                                      only with ResidualEnvConfig.privileged, for
                                                      an asymmetric critic; the actor of
                                                      agents.policies.PrivilegedCriticPolicy
                                                      never sees them
    ========================================  ======  ======================================

    History entry (per decision): contact force f (z, load cell) / 5 N; penetration
    d = z_o + radius - z_wall of the controller's wall model / 1 mm; f_c - f / 5 N; h_Id - h_I per
    arm / [0.2 N; 0.02 N m]; base torque (normalised) / 0.1; the action. The window starts filled
    with the reset values. ``contact_phase`` exists when ``history > 0`` or ``features``, ``history``
    and the two features when their own setting is on (ResidualEnvConfig.history / .features).

    Measured quantities only: h_I is T3.43 on the measured wrenches with the measured
    (motion-capture) object pose and the nominal grasp points; the integrals are rectangle sums
    over the decisions, reset to zero when contact is commanded. ``base_action`` is zero for
    ``base="none"``. Default size for N = 2, setpoint (A = 22), k = 8, features on:
    105 + 8 * 49 + 13 = 510 floats; joint_torque (A = 12): 95 + 8 * 39 + 13 = 420; without history
    and features (the layout of the agents trained before the identification observation) 94.
    Two Pandas (nj = 7): setpoint 111 + 8 * 51 + 15 = 534, joint_torque (A = 14) 103 + 8 * 43 + 15 = 462,
    without history and features 102.
    """
    n_act = nj * n_arms if n_action is None else n_action
    slices: dict[str, slice] = {}
    start = 0
    for name, scale in _observation_parts(n_arms, n_act, history, features, nj, privileged):
        slices[name] = slice(start, start + scale.size)
        start += scale.size
    return ObservationLayout(slices, start)


class ResidualObservation:
    """The learner's observation (:func:`residual_observation_layout`) assembled from the plant env's,
    and its state over the episode: the error integrals (rectangle sums over the decisions, reset to
    zero when contact becomes commanded), the window of the last ``config.history`` decisions and the
    episode's privileged features.

    :meth:`observe` is one compiled call (:meth:`coop_envs.agents.obs_kernel.ObservationKernel.observe`)
    on preallocated buffers, :meth:`observe_reference` the NumPy reference; both give the same float32
    observation bit for bit and update the same state.

    Args:
        config: the env's config (``history``, ``features``, ``privileged``, ``decision_hz``).
        inner_layout: the plant env's observation layout.
        n_arms, nj, n_action: arms, joints per arm, action size.
        duration: the scenario's duration [s] (the ``phase`` part).
        wall: the controller's wall model (penetration and the wall-stiffness estimate).
        grasp_o: the nominal grasp points in the object frame (N, 3) [m].
        chains: the controller's model arms as compiled chains (the gravity feature).
        limit: the plant's torque limits (nj N,) [N m], the base action's normalisation.
    """

    def __init__(self, config: ResidualEnvConfig, inner_layout: ObservationLayout, n_arms: int, nj: int,
                 n_action: int, duration: float, wall: EnvironmentModel, grasp_o: Array, chains: list[Chain],
                 limit: Array) -> None:
        cfg = self.config = config
        self.inner_layout = inner_layout
        self.duration, self.wall, self.limit = duration, wall, limit
        self.layout = residual_observation_layout(n_arms, n_action, cfg.history, cfg.features, nj, cfg.privileged)
        parts = _observation_parts(n_arms, n_action, cfg.history, cfg.features, nj, cfg.privileged)
        self.scale = np.concatenate([scale for _, scale in parts])
        self.entry_size = sum(scale.size for _, scale in _history_entry_parts(n_arms, n_action, nj))
        self.history = np.zeros((max(cfg.history, 1), self.entry_size))
        self.integral = np.zeros(self.layout.size)
        self.privileged = np.zeros(privileged_size(n_arms))  # this episode's plant parameters (cfg.privileged)
        self.kernel = ObservationKernel(
            inner_layout.slices, self.layout.slices, n_arms, nj, n_action,
            np.array([cfg.decision_hz, duration, wall.object_radius, wall.wall_position, wall.stiffness]),
            grasp_o, chains, self.scale, limit,
        )

    def errors(self, inner_obs: NDArray[np.float32]) -> dict[str, Array]:
        """The tracking errors (SI units) at the inner observation ``inner_obs``, by layout part name (reference
        path). The rotation error and the measured internal wrench come from the compiled primitive
        :func:`coop_envs.agents.obs_kernel.object_terms` that the fast path calls too: NumPy would
        compute their small matrix products and the 6x6 solve in BLAS/LAPACK's summation order, which
        compiled code cannot reproduce bit for bit."""
        o = inner_obs.astype(float)
        lay = self.inner_layout
        rot_err, h_int = self.kernel.object_terms(lay.get(o, "object_quat"), lay.get(o, "wrench"),
                                                  lay.get(o, "ref_rot"))
        f_err = lay.get(o, "ref_contact_force")[2:] - lay.get(o, "contact_force")[2:]
        return {
            "pose_error": lay.get(o, "ref_pos") - lay.get(o, "object_pos"),
            "rotation_error": rot_err,
            "velocity_error": lay.get(o, "ref_vel") - lay.get(o, "object_vel"),
            "angular_velocity_error": lay.get(o, "ref_angvel") - lay.get(o, "object_angvel"),
            "internal_wrench_error": lay.get(o, "ref_internal_wrench") - h_int,
            "contact_force_error": f_err,
        }

    def observe(self, inner_obs: NDArray[np.float32], base: Array, residual: Array, contact: bool, integrate: bool,
                fill_history: bool) -> tuple[NDArray[np.float32], bool]:
        """(the learner's observation, whether contact is commanded) at the inner observation ``inner_obs``
        with the base action ``base`` and the held action ``residual``; ``contact``: the flag of the last
        observation; ``integrate``: add this decision's errors to the integrals (reset to zero when contact
        becomes commanded); ``fill_history``: fill the window (reset). One compiled call."""
        obs, contact = self.kernel.observe(inner_obs, base, residual, self.integral, self.history, integrate,
                                           fill_history, contact)
        if self.config.privileged:  # constant over the episode; the reference's arithmetic, entry by entry
            sl = self.layout.slices["privileged"]
            obs[sl] = np.clip(self.privileged / self.scale[sl], -OBS_CLIP, OBS_CLIP)
        return obs, contact

    def observe_reference(self, inner_obs: NDArray[np.float32], base: Array, residual: Array, contact: bool,
                          integrate: bool, fill_history: bool) -> tuple[NDArray[np.float32], bool]:
        """:meth:`observe` in NumPy (the reference). The gravity feature g(q) is the controller's arm
        model's by the compiled chain (:meth:`coop_envs.agents.obs_kernel.ObservationKernel.gravity`, the
        fast path's too; it equals Pinocchio's g(q) to 1e-12, not bit for bit)."""
        o = inner_obs.astype(float)
        lay = self.inner_layout
        s = self.layout.slices
        cfg = self.config
        out = np.empty(self.layout.size)
        errors = self.errors(inner_obs)
        f_c = float(lay.get(o, "ref_contact_force")[2])
        commanded = f_c > 0.0
        if commanded and not contact:
            self.integral[:] = 0.0
        for name, value in errors.items():
            out[s[name]] = value
        for name, source in _INTEGRALS.items():
            if integrate:
                self.integral[s[name]] += errors[source] / cfg.decision_hz
            out[s[name]] = self.integral[s[name]]
        out[s["contact_force_command"]] = f_c
        if "contact_phase" in s:
            out[s["contact_phase"]] = float(commanded)
        out[s["phase"]] = lay.get(o, "time")[0] / self.duration
        q = lay.get(o, "q")
        out[s["q"]] = q
        out[s["qd"]] = lay.get(o, "qd")
        out[s["base_action"]] = base
        out[s["previous_residual"]] = residual
        if cfg.history or cfg.features:
            wall = self.wall
            f = float(lay.get(o, "contact_force")[2])
            depth = float(lay.get(o, "object_pos")[2]) + wall.object_radius - wall.wall_position
            if cfg.history:
                entry = np.concatenate(
                    [[f, depth, float(errors["contact_force_error"][0])], errors["internal_wrench_error"],
                     base, residual]
                )
                if fill_history:
                    self.history[:] = entry
                else:
                    self.history[:-1] = self.history[1:]
                    self.history[-1] = entry
                out[s["history"]] = self.history.ravel()
            if cfg.features:
                out[s["wall_stiffness_estimate"]] = f / (wall.stiffness * depth) if depth > 1e-4 else 0.0
                g = self.kernel.gravity(q)
                out[s["gravity_deficit"]] = base - g / self.limit
        if cfg.privileged:
            out[s["privileged"]] = self.privileged
        return np.clip(out / self.scale, -OBS_CLIP, OBS_CLIP).astype(np.float32), commanded
