"""Two-link hydraulic arm in a vertical plane: rigid-body dynamics and triangle mounts.

Functions over arrays, batch axis first, SI units; the mount geometry and the rigid-body terms
are computed by the compiled kernels of :mod:`ehagym.physics.arm_kernels` (the one implementation
of the arm's dynamics), which these functions broadcast and call (through the elementwise loops of
:mod:`ehagym.physics.array_kernels`); :func:`pack_arm_body` packs an :class:`ArmParams` for them.
The arm is the bench of the paper's section IV: an upper arm (joint 0, shoulder) and a forearm
(joint 1, elbow), each driven by one cylinder through a triangle mount, and a payload disc at the
forearm tip.

Coordinates
-----------
``q1`` is the upper arm's angle from the horizontal [rad], ``q2`` the forearm's angle relative to
the upper arm [rad], both positive counter-clockwise (lifting). World ``x`` points away from
the shoulder, world ``y`` up; gravity is ``-g`` along ``y``.

Dynamics (Lagrange)
-------------------
``M(q) q'' + C(q, q') q' + g(q) = tau`` with, for link ``i`` of mass ``m_i``, length ``l_i``,
centre of mass at ``c_i`` from its proximal joint and inertia ``I_i`` about its centre of mass,
and the payload (mass ``m_p``, disc inertia ``I_p``) lumped into the forearm::

    J1 = I1 + m1 c1^2                       (upper arm about the shoulder)
    s2 = m2 c2 + m_p l2                     (first moment of forearm + payload about the elbow)
    J2 = I2 + m2 c2^2 + I_p + m_p l2^2      (forearm + payload about the elbow)
    M11 = J1 + J2 + (m2 + m_p) l1^2 + 2 l1 s2 cos q2 + m_r1 L1'(q1)^2
    M12 = J2 + l1 s2 cos q2
    M22 = J2 + m_r2 L2'(q2)^2
    C q' = [-l1 s2 sin q2 (2 q1' q2' + q2'^2) + m_r1 L1' L1'' q1'^2,
             l1 s2 sin q2 q1'^2               + m_r2 L2' L2'' q2'^2]
    g(q) = g [(m1 c1 + (m2 + m_p) l1) cos q1 + s2 cos(q1 + q2),  s2 cos(q1 + q2)]

``m_r`` is each cylinder's own moving mass (piston and rod): its kinetic energy
``m_r y'^2 / 2`` with ``y' = L'(q) q'`` enters the Lagrangian, which gives the ``m_r L'^2`` terms
of ``M`` and the ``m_r L' L'' q'^2`` terms of ``C q'``; the total energy :func:`energy` is then
exactly conserved by the unforced, undamped arm. The rod's weight (about 1.5 N) is neglected.

Triangle mount
--------------
The cylinder spans a pivot at distance ``a`` from the joint (on the proximal body) and one at
``b`` (on the driven link). With ``phi = q + offset``::

    L(q) = sqrt(a^2 + b^2 + 2 a b sin(phi))            (law of cosines; the paper's formula)
    L'(q) = a b cos(phi) / L                           (the moment arm)
    L''(q) = -(a b sin(phi) + L'^2) / L

The mount is described by the angle ``phi_mid`` at mid-stroke (0: largest moment arm) and the
joint angle ``q_mid`` there, so ``offset = phi_mid - q_mid``; cylinder position
``y = L(q) - L(q_mid)`` (0 at mid-stroke, positive extends the rod). ``L' > 0`` on the working
range, so extending a cylinder lifts its link and gravity loads the cap side. The joint torque
from a cylinder force ``F`` (positive pushes) is ``tau = F L'(q)`` (virtual work).
"""

from __future__ import annotations

import functools
import math
from typing import Annotated, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator
from pydantic.dataclasses import dataclass

from ehagym.physics import array_kernels
from ehagym.physics.arm_equations import (
    J_EA,
    J_ERR,
    J_G,
    J_J2,
    J_L1,
    J_L1S2,
    J_L2,
    J_M00C,
    J_MR1,
    J_MR2,
    J_S1,
    J_S2,
    J_SA,
    N_PARAMS_ARM,
)
from ehagym.physics.params import CONFIG, ParameterError, params_from_dict
from ehagym.physics.params import bounded_field as _f

__all__ = [
    "ArmParams",
    "TriangleMount",
    "arm_derivative",
    "arm_params_from_dict",
    "bias_forces",
    "cylinder_from_joint",
    "energy",
    "forward_dynamics",
    "gravity_torque",
    "inverse_dynamics",
    "joint_from_cylinder",
    "mass_matrix",
    "mount_curvature",
    "mount_terms",
    "mount_length",
    "mount_lever",
    "pack_arm_body",
    "tip_jacobian",
    "tip_position",
    "tip_torque",
]

Array = NDArray[np.float64]

_DEG = math.pi / 180.0


@dataclass(config=CONFIG)
class TriangleMount:
    """Triangle mount of a cylinder on a revolute joint, ``L = sqrt(a^2 + b^2 + 2ab sin(q + offset))``.

    Attributes
    ----------
    a : float
        Distance from the joint to the cylinder's base pivot [m] (paper, shoulder: 0.322 m).
    b : float
        Distance from the joint to the rod-end pivot on the driven link [m] (shoulder: 0.045 m).
    phi_mid : float
        Mount angle ``phi = q + offset`` at mid-stroke [rad]; 0 puts the largest moment arm
        ``ab / sqrt(a^2 + b^2)`` at mid-stroke (assumption: 0).
    q_mid : float
        Joint angle at which the cylinder is at mid-stroke [rad].
    """

    a: Annotated[float, _f(0.322, 0.0, 10.0, "base-pivot distance [m]")] = 0.322
    b: Annotated[float, _f(0.045, 0.0, 10.0, "rod-end pivot distance [m]")] = 0.045
    phi_mid: Annotated[float, _f(0.0, -1.2, 1.2, "mount angle at mid-stroke [rad]", open_lo=False)] = 0.0
    q_mid: Annotated[float, _f(0.0, -math.pi, math.pi, "mid-stroke joint angle [rad]", open_lo=False)] = 0.0

    @model_validator(mode="after")
    def _check(self) -> TriangleMount:
        if not self.b < self.a:
            raise ValueError(f"need b < a so that L > 0 (got a={self.a} m, b={self.b} m)")
        return self

    @property
    def offset(self) -> float:
        """Angle offset with ``phi = q + offset`` [rad]."""
        return self.phi_mid - self.q_mid

    @property
    def L_mid(self) -> float:
        """Pivot-to-pivot cylinder length at mid-stroke [m]."""
        return math.sqrt(self.a**2 + self.b**2 + 2.0 * self.a * self.b * math.sin(self.phi_mid))

    @property
    def lever_mid(self) -> float:
        """Moment arm ``dL/dq`` at mid-stroke [m]."""
        return self.a * self.b * math.cos(self.phi_mid) / self.L_mid


@dataclass(config=CONFIG)
class ArmParams:
    """Rigid-body and mount parameters of the two-link arm (SI); defaults are ``docs/arm.md``'s.

    Table I's ``m_1f = 3.511 kg`` and ``m_2f = 1.739 kg`` are read as the masses of the upper arm
    (with everything it carries: the forearm cylinder's body and valve) and of the forearm. The
    links are taken as uniform bars (centre of mass at mid-length, ``I = m l^2 / 12``).

    Attributes
    ----------
    l1, l2 : float
        Link lengths, shoulder-elbow and elbow-payload [m] (assumption: 0.25 m each).
    m1, m2 : float
        Link masses [kg] (Table I ``m_1f``, ``m_2f``).
    com1, com2 : float
        Centre-of-mass distance from the proximal joint as a fraction of the link length [-]
        (assumption: 0.5, uniform bar).
    gyr1, gyr2 : float
        Inertia about the centre of mass as a fraction of ``m l^2`` [-] (1/12: uniform bar).
    m_payload : float
        Payload disc at the forearm tip [kg] (paper: 1 kg).
    r_payload : float
        Payload disc radius [m] (assumption: 0.05 m); its inertia ``m r^2 / 2`` about its axis.
    gravity : float
        Gravitational acceleration [m/s^2].
    shoulder : TriangleMount
        Upper-arm cylinder mount (paper's ``a_1 = 0.322 m``, ``b_1 = 0.045 m``); ``q_mid`` is
        the upper arm's angle at mid-stroke (assumption: -15 deg, drooping).
    elbow : TriangleMount
        Forearm cylinder mount (base pivot on the upper arm; assumption: ``a = 0.20 m``,
        ``b = 0.045 m``, ``phi_mid = -6 deg`` so that the full 80 mm stroke stays clear of the
        mount's dead points); ``q_mid`` is the elbow angle at mid-stroke (assumption: -45 deg,
        the forearm at -60 deg absolute).
    """

    l1: Annotated[float, _f(0.25, 0.0, 10.0, "upper arm length [m]")] = 0.25
    l2: Annotated[float, _f(0.25, 0.0, 10.0, "forearm length [m]")] = 0.25
    m1: Annotated[float, _f(3.511, 0.0, 1e3, "upper arm mass [kg]")] = 3.511
    m2: Annotated[float, _f(1.739, 0.0, 1e3, "forearm mass [kg]")] = 1.739
    com1: Annotated[float, _f(0.5, 0.0, 1.0, "upper arm CoM fraction [-]", open_lo=False)] = 0.5
    com2: Annotated[float, _f(0.5, 0.0, 1.0, "forearm CoM fraction [-]", open_lo=False)] = 0.5
    gyr1: Annotated[float, _f(1 / 12, 0.0, 1.0, "inertia/(m l^2) [-]", open_lo=False)] = 1 / 12
    gyr2: Annotated[float, _f(1 / 12, 0.0, 1.0, "inertia/(m l^2) [-]", open_lo=False)] = 1 / 12
    m_payload: Annotated[float, _f(1.0, 0.0, 1e3, "payload mass [kg]", open_lo=False)] = 1.0
    r_payload: Annotated[float, _f(0.05, 0.0, 1.0, "payload disc radius [m]", open_lo=False)] = 0.05
    gravity: Annotated[float, _f(9.81, 0.0, 100.0, "gravity [m/s^2]", open_lo=False)] = 9.81
    shoulder: TriangleMount = Field(
        default_factory=lambda: TriangleMount(a=0.322, b=0.045, phi_mid=0.0, q_mid=-15.0 * _DEG)
    )
    elbow: TriangleMount = Field(
        default_factory=lambda: TriangleMount(a=0.20, b=0.045, phi_mid=-6.0 * _DEG, q_mid=-45.0 * _DEG)
    )

    # ---- derived quantities (never stored) -------------------------------------------------
    @property
    def mounts(self) -> tuple[TriangleMount, TriangleMount]:
        """``(shoulder, elbow)`` mounts, in joint order."""
        return (self.shoulder, self.elbow)

    @property
    def J1(self) -> float:
        """Upper arm's inertia about the shoulder [kg m^2]."""
        c1 = self.com1 * self.l1
        return self.gyr1 * self.m1 * self.l1**2 + self.m1 * c1**2

    @property
    def J2(self) -> float:
        """Forearm + payload inertia about the elbow [kg m^2]."""
        c2 = self.com2 * self.l2
        i_p = 0.5 * self.m_payload * self.r_payload**2
        return self.gyr2 * self.m2 * self.l2**2 + self.m2 * c2**2 + i_p + self.m_payload * self.l2**2

    @property
    def s1(self) -> float:
        """Gravity moment coefficient of the shoulder, ``m1 c1 + (m2 + m_p) l1`` [kg m]."""
        return self.m1 * self.com1 * self.l1 + (self.m2 + self.m_payload) * self.l1

    @property
    def s2(self) -> float:
        """First moment of forearm + payload about the elbow, ``m2 c2 + m_p l2`` [kg m]."""
        return self.m2 * self.com2 * self.l2 + self.m_payload * self.l2

    @property
    def q_mid(self) -> tuple[float, float]:
        """Joint angles ``(q1, q2)`` at mid-stroke of both cylinders [rad]."""
        return (self.shoulder.q_mid, self.elbow.q_mid)


def arm_params_from_dict(data: dict[str, Any] | None, *, where: str = "arm") -> ArmParams:
    """Build :class:`ArmParams` from a mapping (``arm:`` section of a YAML config).

    Angles may be given in degrees with the keys ``phi_mid_deg`` / ``q_mid_deg`` inside the
    ``shoulder`` and ``elbow`` sub-mappings (converted to radians).

    Raises
    ------
    ParameterError
        On an unknown key, wrong type or out-of-range value.
    """
    data = dict(data or {})
    for key in ("shoulder", "elbow"):
        if key in data:
            sub = dict(data[key] or {})
            for name in ("phi_mid", "q_mid"):
                if f"{name}_deg" in sub:
                    if name in sub:
                        raise ParameterError(f"{where}.{key}: give {name} or {name}_deg, not both")
                    sub[name] = float(sub.pop(f"{name}_deg")) * _DEG
            data[key] = params_from_dict(TriangleMount, sub, where=f"{where}.{key}")
    return params_from_dict(ArmParams, data, where=where)


# ---- the kernels' packed vector ------------------------------------------------------------
def pack_arm_body(arm: ArmParams, m_rod: tuple[float, float] = (0.0, 0.0)) -> NDArray[np.float64]:
    """The arm's part of the packed vector, shape ``(N_PARAMS_ARM,)``.

    Links, mounts and the cylinders' moving masses ``m_rod`` [kg] (and the joint error scales).

    The actuator slots are zero: enough for the rigid-body and mount kernels (mass matrix, bias
    forces, tip torque, mount geometry), which read only the arm's slots. The layout is that of
    :mod:`ehagym.physics.arm_kernels` (its indices ``J_*``);
    :func:`ehagym.physics.coupled.pack_arm` fills the actuator slots.
    """
    a = arm
    out = np.zeros(N_PARAMS_ARM)
    out[J_L1], out[J_L2], out[J_L1S2], out[J_S1], out[J_S2] = a.l1, a.l2, a.l1 * a.s2, a.s1, a.s2
    out[J_M00C] = a.J1 + a.J2 + (a.m2 + a.m_payload) * a.l1**2  # M11 = J1 + J2 + (m2 + m_p) l1^2 + ...
    out[J_J2], out[J_G] = a.J2, a.gravity
    out[J_MR1], out[J_MR2] = float(m_rod[0]), float(m_rod[1])
    for base, m in ((J_SA, a.shoulder), (J_EA, a.elbow)):
        out[base], out[base + 1], out[base + 2], out[base + 3] = m.a, m.b, m.offset, m.L_mid
    for i, m in enumerate(a.mounts):
        out[J_ERR + i] = 1e-6 / m.lever_mid
        out[J_ERR + 2 + i] = 1e-4 / m.lever_mid
    return out


# ---- triangle mount --------------------------------------------------------------------------
def _flat(*arrays: ArrayLike) -> tuple[tuple[int, ...], list[Array]]:
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    return arrs[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in arrs]


def mount_terms(q: ArrayLike, m: TriangleMount) -> tuple[Array, Array, Array]:
    """``L(q)`` [m], ``dL/dq`` [m/rad] and ``d^2L/dq^2`` [m/rad^2] of a mount in one pass."""
    shape, (qf,) = _flat(q)
    ell, lev, curv = array_kernels.v_mount(qf, float(m.a), float(m.b), float(m.offset))
    return ell.reshape(shape), lev.reshape(shape), curv.reshape(shape)


def mount_length(q: ArrayLike, m: TriangleMount) -> Array:
    """Cylinder pivot-to-pivot length ``L(q)`` [m] for joint angle ``q`` [rad]."""
    return mount_terms(q, m)[0]


def mount_lever(q: ArrayLike, m: TriangleMount) -> Array:
    """Moment arm ``dL/dq = a b cos(phi) / L`` [m/rad]."""
    return mount_terms(q, m)[1]


def mount_curvature(q: ArrayLike, m: TriangleMount) -> Array:
    """Second derivative ``d^2L/dq^2 = -(a b sin(phi) + L'^2) / L`` [m/rad^2]."""
    return mount_terms(q, m)[2]


def cylinder_from_joint(
    q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, m: TriangleMount
) -> tuple[Array, Array, Array]:
    """Map a joint motion to cylinder space.

    Parameters
    ----------
    q, qd, qdd : array_like
        Joint angle [rad], rate [rad/s] and acceleration [rad/s^2].
    m : TriangleMount
        The mount.

    Returns
    -------
    y, yd, ydd : ndarray
        Cylinder position from mid-stroke [m], velocity [m/s], acceleration [m/s^2]:
        ``y = L - L_mid``, ``y' = L' q'``, ``y'' = L' q'' + L'' q'^2``.
    """
    qd = np.asarray(qd, dtype=float)
    ell, lev, curv = mount_terms(q, m)
    return ell - m.L_mid, lev * qd, lev * np.asarray(qdd, dtype=float) + curv * qd * qd


def joint_from_cylinder(
    y: ArrayLike, yd: ArrayLike, ydd: ArrayLike, m: TriangleMount
) -> tuple[Array, Array, Array]:
    """Inverse of :func:`cylinder_from_joint` on the branch ``|phi| < pi/2`` (``L' > 0``).

    Parameters
    ----------
    y, yd, ydd : array_like
        Cylinder position from mid-stroke [m], velocity [m/s], acceleration [m/s^2].
    m : TriangleMount
        The mount.

    Returns
    -------
    q, qd, qdd : ndarray
        Joint angle [rad], rate [rad/s], acceleration [rad/s^2].

    Raises
    ------
    ValueError
        If a length is outside the mount's reach ``[a - b, a + b]``.
    """
    ell = m.L_mid + np.asarray(y, dtype=float)
    s = (ell * ell - m.a * m.a - m.b * m.b) / (2.0 * m.a * m.b)
    if np.any(np.abs(s) > 1.0):
        raise ValueError(f"cylinder length outside the mount's reach [{m.a - m.b}, {m.a + m.b}] m")
    q = np.arcsin(s) - m.offset
    _, lev, curv = mount_terms(q, m)
    qd = np.asarray(yd, dtype=float) / lev
    qdd = (np.asarray(ydd, dtype=float) - curv * qd * qd) / lev
    return q, qd, qdd


# ---- rigid-body dynamics ---------------------------------------------------------------------
def _rod(m_rod: ArrayLike) -> tuple[float, float]:
    r = np.asarray(m_rod, dtype=float).reshape(2)
    return float(r[0]), float(r[1])


@functools.lru_cache(maxsize=256)
def _body_cached(p: ArmParams, m_rod: tuple[float, float]) -> Array:
    return pack_arm_body(p, m_rod)


def _body(p: ArmParams, m_rod: ArrayLike) -> Array:
    """The kernels' packed arm vector (:func:`pack_arm_body`), cached."""
    return _body_cached(p, _rod(m_rod))


def _joint_pairs(*arrays: ArrayLike) -> tuple[tuple[int, ...], list[Array]]:
    """Broadcast ``(..., 2)`` arrays; return the batch shape and each one's two columns, flat."""
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    shape = arrs[0].shape[:-1]
    cols: list[Array] = []
    for a in arrs:
        cols.append(np.ascontiguousarray(a[..., 0]).reshape(-1))
        cols.append(np.ascontiguousarray(a[..., 1]).reshape(-1))
    return shape, cols


def mass_matrix(q: ArrayLike, p: ArmParams, m_rod: ArrayLike = (0.0, 0.0)) -> Array:
    """Mass matrix ``M(q)`` [kg m^2], shape ``(..., 2, 2)``; ``m_rod`` [kg] the cylinders' moving masses."""
    shape, (q1, q2) = _joint_pairs(q)
    return array_kernels.v_arm_mass(q1, q2, _body(p, m_rod)).reshape(shape + (2, 2))


def gravity_torque(q: ArrayLike, p: ArmParams) -> Array:
    """Gravity term ``g(q)`` [N m], shape ``(..., 2)`` (the torque the joints must supply to hold)."""
    shape, (q1, q2) = _joint_pairs(q)
    return array_kernels.v_arm_gravity(q1, q2, _body(p, (0.0, 0.0))).reshape(shape + (2,))


def bias_forces(q: ArrayLike, qd: ArrayLike, p: ArmParams, m_rod: ArrayLike = (0.0, 0.0)) -> Array:
    """``C(q, q') q' + g(q)`` [N m], shape ``(..., 2)``."""
    shape, (q1, q2, w1, w2) = _joint_pairs(q, qd)
    return array_kernels.v_arm_bias(q1, q2, w1, w2, _body(p, m_rod)).reshape(shape + (2,))


def forward_dynamics(
    q: ArrayLike, qd: ArrayLike, tau: ArrayLike, p: ArmParams, m_rod: ArrayLike = (0.0, 0.0)
) -> Array:
    """Joint accelerations ``q'' = M^-1 (tau - C q' - g)`` [rad/s^2], shape ``(..., 2)``.

    Same terms as :func:`mass_matrix` and :func:`bias_forces`, solved with the explicit 2x2
    inverse (the arithmetic of the coupled plant's right-hand side).
    """
    shape, (q1, q2, w1, w2, t0, t1) = _joint_pairs(q, qd, tau)
    return array_kernels.v_arm_accel(q1, q2, w1, w2, t0, t1, _body(p, m_rod)).reshape(shape + (2,))


def inverse_dynamics(
    q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, p: ArmParams, m_rod: ArrayLike = (0.0, 0.0)
) -> Array:
    """Joint torques ``tau = M q'' + C q' + g`` [N m], shape ``(..., 2)``."""
    m = mass_matrix(q, p, m_rod)
    qdd = np.asarray(qdd, dtype=float)
    return np.einsum("...ij,...j->...i", m, qdd) + bias_forces(q, qd, p, m_rod)


def tip_position(q: ArrayLike, p: ArmParams) -> Array:
    """Payload (forearm tip) position in the world frame [m], shape ``(..., 2)``."""
    q = np.asarray(q, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack([p.l1 * np.cos(q1) + p.l2 * np.cos(q12), p.l1 * np.sin(q1) + p.l2 * np.sin(q12)], axis=-1)


def tip_jacobian(q: ArrayLike, p: ArmParams) -> Array:
    """Jacobian ``d(tip)/dq`` [m/rad], shape ``(..., 2, 2)``; ``tau = J^T f`` for a tip force ``f``."""
    shape, (q1, q2) = _joint_pairs(q)
    return array_kernels.v_tip_jac(q1, q2, _body(p, (0.0, 0.0))).reshape(shape + (2, 2))


def tip_torque(q: ArrayLike, f_tip: ArrayLike, p: ArmParams) -> Array:
    """Joint torques [N m] of a world-frame force ``f_tip`` [N] on the payload, ``J^T f``."""
    shape, (q1, q2, fx, fy) = _joint_pairs(q, f_tip)
    return array_kernels.v_tip_torque(q1, q2, fx, fy, _body(p, (0.0, 0.0))).reshape(shape + (2,))


def energy(q: ArrayLike, qd: ArrayLike, p: ArmParams, m_rod: ArrayLike = (0.0, 0.0)) -> Array:
    """Kinetic + potential energy [J] (potential zero with both links horizontal at the shoulder height)."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    m = mass_matrix(q, p, m_rod)
    kin = 0.5 * np.einsum("...i,...ij,...j->...", qd, m, qd)
    pot = p.gravity * (p.s1 * np.sin(q[..., 0]) + p.s2 * np.sin(q[..., 0] + q[..., 1]))
    return kin + pot


def arm_derivative(x: ArrayLike, tau: ArrayLike, p: ArmParams, m_rod: ArrayLike = (0.0, 0.0)) -> Array:
    """Right-hand side of the arm alone, state ``[q1, q2, q1', q2']`` (..., 4), torques ``tau`` [N m]."""
    x = np.asarray(x, dtype=float)
    tau = np.asarray(tau, dtype=float)
    out = np.empty(np.broadcast_shapes(x.shape, tau.shape[:-1] + (4,)))
    out[..., 0:2] = x[..., 2:4]
    out[..., 2:4] = forward_dynamics(x[..., 0:2], x[..., 2:4], tau, p, m_rod)
    return out
