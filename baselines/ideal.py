"""Task-space impedance of "ideal" manipulators with a commanded internal wrench (spec controllers.md §4).

Each ideal manipulator is a free end-effector (EE) body welded to the sphere and driven by a
commanded wrench u_i (world axes, at the EE's centre of mass = its grasp point). Its dynamics are
M_i xdd_i = u_i + M_i g - h_i, with h_i the wrench the EE exerts on the object (N, N m). The
controller commands

    u_i = h_i^Sigma - M_i g,   h^Sigma = h^x + h^w,
    h_i^x = M_i xdd_i^d - D_i (xd_i - xd_i^d) - h_i^K(x_i, x_i^d) + h_i^ff,

so that the closed loop is the impedance of Erhart & Hirche (report eq. 19, EE-on-object sign
convention): M_i (xdd_i - xdd_i^d) + D_i (xd_i - xd_i^d) + h_i^K = h_i^d - h_i, with the EE's own
inertia as impedance inertia (no force feedback is needed: the EE body is the linearised
manipulator). h^K is the geometrically consistent isotropic stiffness
(:func:`coop_envs.allocator.geometric_stiffness_wrench`), D_i = blkdiag(d_t I, d_r I).
h^ff = G^+ [m_o (a_c - g); I_o dw_c] is the motion-inducing feedforward for the object's inertia
and weight along the commanded trajectory (sphere: no gyroscopic term). h^w carries the desired
internal wrench h^int,d (observation ``ref_internal_wrench``):

- ``nullspace``: h^w = h^int,d (:func:`coop_envs.allocator.nullspace_command`);
- ``allocator``: h^w from report eq. 32 (:func:`coop_envs.allocator.allocate`), so that the
  internal wrench of h^Sigma by definition 2 is exactly h^int,d.

Desired EE trajectories come from the commanded object trajectory (``ref_*``) through the rigid
grasp (r_i^o, R_i^o) read once per episode from the first observation (EE and object poses).
``ee_state`` selects the EE state x_i fed back: ``measured`` (the observation's EE poses and
twists) or ``rigid_grasp`` (the object's measured pose and twist through the captured grasp: the
report's rigid-grasp idealisation, blind to the welds' micrometre compliance and to per-arm
float32 rounding of the observation). Units: SI, world axes; gravity along -x.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from coop_envs.baselines import ideal_kernel
from coop_envs.baselines.config import CONTROLLER_DIR
from coop_envs.baselines.policy import ControllerPolicy, kernel_observation
from numpy.typing import NDArray

from coop_envs.allocator import allocate, geometric_stiffness_wrench, nullspace_command
from coop_envs.config import load_named, non_negative, positive
from coop_envs.env import ObservationLayout, observation_layout
from coop_envs.errors import ConfigError
from coop_envs.geometry import grasp_matrix, grasp_pinv, matrix_to_rotvec, quat_to_matrix

Array = NDArray[np.float64]



@dataclass(frozen=True)
class IdealImpedanceConfig:
    """Impedance gains, internal-wrench approach and the controller's models (configs/controllers/ideal_*.yaml).

    Defaults: critically damped 5 Hz translational impedance of a 1 kg EE; the rotational gains are
    critically damped for a 0.01 kg m^2 EE but not matched to the translational ones
    (K_r/j = 5000 s^-2 against K_t/m = 1000 s^-2), the general case of docs/open_question.md.
    """

    name: str = "ideal_nullspace"
    description: str = ""
    approach: Literal["nullspace", "allocator"] = "nullspace"
    ee_state: Literal["rigid_grasp", "measured"] = "rigid_grasp"
    orientation_error: Literal["thesis", "log"] = "thesis"
    """The stiffness moment's orientation error e(R_d, R): "thesis" = sin(theta) axis (T3.13, valid below
    pi/2; the report's and thesis's form), "log" = theta axis (the log map, valid over [0, pi]), as
    CascadeConfig.orientation_error."""
    stiffness_translation: float = 1000.0
    """K_t (N/m)."""
    stiffness_rotation: float = 50.0
    """K_r (N m/rad)."""
    damping_translation: float = 63.25
    """d_t (N s/m); 2 sqrt(K_t m) = 63.25 for m = 1 kg."""
    damping_rotation: float = 1.414
    """d_r (N m s/rad); 2 sqrt(K_r j) = 1.414 for j = 0.01 kg m^2."""
    ee_mass: float = 1.0
    """The controller's model of each EE's mass m (kg)."""
    ee_inertia: float = 0.01
    """The controller's model of each EE's (isotropic) rotational inertia j (kg m^2)."""
    object_mass: float = 0.1
    """m_o (kg) for the feedforward; 0 disables the object feedforward."""
    object_inertia: float = 4.0e-4
    """I_o (kg m^2), isotropic (sphere: 0.4 m_o r^2)."""
    gravity: tuple[float, float, float] = (-9.81, 0.0, 0.0)
    """g (m/s^2, world)."""
    force_limit: float = 50.0
    """Force (N) of action 1.0 (the env's SceneParams.ideal_force_limit)."""
    moment_limit: float = 5.0
    """Moment (N m) of action 1.0 (the env's SceneParams.ideal_moment_limit)."""

    def __post_init__(self) -> None:
        if self.orientation_error not in ("thesis", "log"):
            raise ConfigError(f"orientation_error: expected 'thesis' or 'log', got {self.orientation_error!r}")
        for name in (
            "stiffness_translation",
            "stiffness_rotation",
            "damping_translation",
            "damping_rotation",
            "ee_mass",
            "ee_inertia",
            "object_inertia",
            "force_limit",
            "moment_limit",
        ):
            positive(name, getattr(self, name))
        non_negative("object_mass", self.object_mass)

    def ee_inertia_blocks(self, n_arms: int) -> Array:
        """M_i = blkdiag(m I3, j I3) for every arm, shape (n_arms, 6, 6) (kg, kg m^2)."""
        m = np.diag([self.ee_mass] * 3 + [self.ee_inertia] * 3)
        return np.repeat(m[None], n_arms, axis=0)

    def action_scale(self, n_arms: int) -> Array:
        """Physical value of action 1.0 per entry, shape (6 n_arms,) (N, N m)."""
        return np.tile(np.array([self.force_limit] * 3 + [self.moment_limit] * 3), n_arms)


def load_ideal_config(name_or_path: str | Path) -> IdealImpedanceConfig:
    """An ideal-impedance config by name (configs/controllers/NAME.yaml) or by YAML path."""
    return load_named(IdealImpedanceConfig, CONTROLLER_DIR, name_or_path, "ideal controller config", "ideal_*.yaml")


def _rotations(quats: Array) -> Array:
    """Rotation matrices (n, 3, 3) from unit quaternions [w x y z] (n, 4), renormalised."""
    return np.array([quat_to_matrix(q / np.linalg.norm(q)) for q in quats])


class IdealImpedanceController:
    """Stateful controller for one env instance; ``compute(obs)`` returns the EE wrenches u (6N,) (N, N m).

    ``compiled`` (default): the step is :func:`coop_envs.baselines.ideal_kernel.ideal_step`, the
    compiled function the fused loop (:mod:`coop_envs.baselines.fused`) also runs, from
    :meth:`kernel_args`; ``compiled=False``: :meth:`compute_numpy`, the numpy implementation of the
    same equations (the reference; it agrees to round-off, tests/test_ideal.py). Both keep the grasp
    and h^x in the same arrays (``grasp_r``, ``grasp_rot``, ``motion_wrench``).
    """

    def __init__(self, config: IdealImpedanceConfig, n_arms: int, compiled: bool = True) -> None:
        self.config = config
        self.n = n_arms
        self.compiled = compiled
        self.layout: ObservationLayout = observation_layout(n_arms, "ideal")
        self.m_blocks = config.ee_inertia_blocks(n_arms)
        self._m_diag = np.array([config.ee_mass] * 3 + [config.ee_inertia] * 3)
        self._d_diag = np.array([config.damping_translation] * 3 + [config.damping_rotation] * 3)
        self._g = np.asarray(config.gravity)
        self._gravity_wrench = np.tile(np.concatenate([config.ee_mass * self._g, np.zeros(3)]), n_arms)
        ip = np.zeros(ideal_kernel.II_SIZE, np.int64)
        ip[ideal_kernel.II_N] = n_arms
        ip[ideal_kernel.II_ALLOCATOR] = config.approach == "allocator"
        ip[ideal_kernel.II_MEASURED] = config.ee_state == "measured"
        ip[ideal_kernel.II_LOG] = config.orientation_error == "log"
        for k, name in ideal_kernel.OBS_OFFSETS.items():
            ip[k] = self.layout.slices[name].start
        fp = np.array([config.stiffness_translation, config.stiffness_rotation, config.damping_translation,
                       config.damping_rotation, config.ee_mass, config.ee_inertia, config.object_mass,
                       config.object_inertia, *config.gravity])
        self.state, self.params, self.views = ideal_kernel.pack_ideal(n_arms, self.layout.size, fp, ip)
        self._initialised = self.views["ist"]  # [0]: 1 once the grasp is read
        self.grasp_r = self.views["grasp_r"]  # (n, 3) r_i^o, object frame (m)
        self.grasp_rot = self.views["grasp_rot"]  # (n, 3, 3) R_i^o, EE frame in the object frame
        self.motion_wrench = self.views["motion"]  # (6n,) last h^x (N, N m)
        self.modulation = np.zeros(0)  # the compiled signature's modulation slot (unused)
        self.tau = np.zeros(6 * n_arms)
        self._obs_shape = (self.layout.size,)

    def reset(self) -> None:
        """Forget the episode: the next ``compute`` re-reads the grasp from its observation."""
        self._initialised[0] = 0

    def kernel_args(self) -> tuple[Any, tuple, tuple, Array, Array]:
        """(ideal_step, state, params, modulation, tau) for compiled callers (no copies); the step is
        None when the controller runs its numpy implementation (``compiled=False``)."""
        return ideal_kernel.ideal_step if self.compiled else None, self.state, self.params, self.modulation, self.tau

    def compute(self, obs: NDArray[Any]) -> Array:
        """The commanded EE wrenches u (6N,) (N, N m, world, not clipped) for one observation."""
        if not self.compiled:
            return self.compute_numpy(obs)
        ideal_kernel.ideal_step(kernel_observation(obs, self._obs_shape), self.state, self.params, self.modulation,
                                self.tau)
        return self.tau

    def compute_numpy(self, obs: NDArray[Any]) -> Array:
        """:meth:`compute` in numpy (the reference implementation)."""
        cfg, lay, n = self.config, self.layout, self.n
        o = np.asarray(obs, dtype=float)
        p_o = lay.get(o, "object_pos")
        r_o = quat_to_matrix(lay.get(o, "object_quat") / np.linalg.norm(lay.get(o, "object_quat")))
        v_o, w_o = lay.get(o, "object_vel"), lay.get(o, "object_angvel")
        p_ee = lay.get(o, "ee_pos").reshape(n, 3)
        r_ee = _rotations(lay.get(o, "ee_quat").reshape(n, 4))
        if not self._initialised[0]:
            self.grasp_r[:] = (p_ee - p_o) @ r_o
            self.grasp_rot[:] = np.einsum("ji,njk->nik", r_o, r_ee)
            self._initialised[0] = 1
        if cfg.ee_state == "measured":
            p, r = p_ee, r_ee
            twist = lay.get(o, "ee_twist").reshape(n, 6)
        else:
            p, r, twist, _ = _rigid_grasp(self.grasp_r, self.grasp_rot, p_o, r_o, v_o, w_o, np.zeros(3), np.zeros(3))
        p_c, r_c = lay.get(o, "ref_pos"), lay.get(o, "ref_rot").reshape(3, 3)
        a_c, dw_c = lay.get(o, "ref_acc"), lay.get(o, "ref_angacc")
        p_d, r_d, twist_d, acc_d = _rigid_grasp(
            self.grasp_r, self.grasp_rot, p_c, r_c, lay.get(o, "ref_vel"), lay.get(o, "ref_angvel"), a_c, dw_c
        )
        h_x = self.motion_wrench.reshape(n, 6)  # a view: h^x is written into motion_wrench
        for i in range(n):
            h_k = geometric_stiffness_wrench(
                p[i], r[i], p_d[i], r_d[i], cfg.stiffness_translation, cfg.stiffness_rotation
            )
            if cfg.orientation_error == "log":  # theta axis of R R_d^T in place of sin(theta) axis
                h_k[3:] = cfg.stiffness_rotation * matrix_to_rotvec(r[i] @ r_d[i].T)
            h_x[i] = self._m_diag * acc_d[i] - self._d_diag * (twist[i] - twist_d[i]) - h_k
        if cfg.object_mass > 0:
            w_ff = np.concatenate([cfg.object_mass * (a_c - self._g), cfg.object_inertia * dw_c])
            self.motion_wrench += grasp_pinv(grasp_matrix(p - p_o)) @ w_ff
        h_int_d = lay.get(o, "ref_internal_wrench")
        if cfg.approach == "nullspace":
            h_sum = nullspace_command(self.motion_wrench, h_int_d)
        else:
            h_sum = self.motion_wrench + allocate(self.motion_wrench, h_int_d, self.m_blocks, p, w_o)
        return h_sum - self._gravity_wrench


def _rigid_grasp(
    grasp_r: Array, grasp_rot: Array, p: Array, r: Array, v: Array, w: Array, a: Array, dw: Array
) -> tuple[Array, Array, Array, Array]:
    """EE poses, twists and accelerations of a rigid body motion through the grasp (r_i^o, R_i^o).

    Body pose p (m), r (body to world), velocity v (m/s), angular velocity w (rad/s), accelerations
    a (m/s^2), dw (rad/s^2), world axes. Returns positions (n, 3), rotations (n, 3, 3), twists
    [v_i; w_i] (n, 6) and accelerations [a_i; dw_i] (n, 6) of the grasp frames.
    """
    arm = grasp_r @ r.T
    wxr = np.cross(w, arm)
    n = len(arm)
    twist = np.hstack([v + wxr, np.tile(w, (n, 1))])
    acc = np.hstack([a + np.cross(dw, arm) + np.cross(w, wxr), np.tile(dw, (n, 1))])
    return p + arm, np.einsum("ij,njk->nik", r, grasp_rot), twist, acc


class IdealImpedancePolicy(ControllerPolicy[IdealImpedanceController]):
    """The ideal-manipulator impedance controller as a policy over the env's normalised actions
    (wrench / action scale); see :mod:`coop_envs.baselines.policy` for ``reset``, ``act`` and ``predict``."""

    def __init__(self, config: IdealImpedanceConfig, n_arms: int = 2, compiled: bool = True) -> None:
        self.config = config
        self.n_arms = n_arms
        super().__init__(functools.partial(IdealImpedanceController, config, n_arms, compiled),
                         config.action_scale(n_arms))
