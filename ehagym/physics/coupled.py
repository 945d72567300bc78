"""The coupled plant: the two-link arm of :mod:`ehagym.physics.arm` driven by two EHAs.

State ``x = [q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]`` with units
``[rad, rad, rad/s, rad/s, Pa, Pa, m, Pa, Pa, m]``, batch axis first (shape ``(..., 10)``);
input ``u`` (..., 2) valve voltages [V]; ``f_tip`` (..., 2) world-frame force [N] on the payload
(``x``, ``y``; ``y`` up). Index 0 is the upper arm (shoulder), 1 the forearm (elbow).

Each actuator is the single EHA of :mod:`ehagym.physics.eha` (eq. (2), (3), (5) and the force of
eq. (4)) whose piston is tied to a joint by its triangle mount: ``y_i = L_i(q_i) - L_i(q_mid)``,
``y_i' = L_i'(q_i) q_i'``. The cylinder force ``F_i = p_ai A_a - p_bi A_b - b y_i' + F_stop``
(eq. (4) without ``K y`` and ``F_L``: the arm has no spring, and the load is the arm itself)
drives the joint with ``tau_i = F_i L_i'(q_i)``; the rigid-body equation
``M q'' + C q' + g = tau + J^T f_tip`` gives ``q''``. Each actuator's ``EHAParams.m`` is read as
its piston-and-rod mass, which enters ``M`` and ``C`` (see :mod:`ehagym.physics.arm`);
``EHAParams.K`` must be 0.

Examples
--------
>>> import numpy as np
>>> from ehagym.physics.coupled import ArmPlantParams, cylinder_kinematics, derivative, equilibrium_state
>>> p = ArmPlantParams()
>>> x = equilibrium_state(np.array([0.01, -0.01]), p)        # holding still at y = (10, -10) mm
>>> y, yd = cylinder_kinematics(x, p)
>>> [round(float(v), 6) for v in y]
[0.01, -0.01]
>>> bool(np.all(np.abs(derivative(x, np.zeros(2), np.zeros(2), p)[2:4]) < 1e-9))
True
"""

from __future__ import annotations

import dataclasses
import functools
import os
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator
from pydantic.dataclasses import dataclass

from ehagym.physics import arm as _arm
from ehagym.physics import arm_kernels as _kernels
from ehagym.physics import array_kernels as _array_kernels
from ehagym.physics import eha as _eha
from ehagym.physics.arm import ArmParams, pack_arm_body
from ehagym.physics.effects import PlantEffects, pack_effects
from ehagym.physics.eha_kernels import N_PARAMS
from ehagym.physics.params import CONFIG, PAPER_CONFIG, EHAParams, load_yaml, pack, params_from_dict

__all__ = [
    "N_STATE",
    "M_ROD",
    "ArmPlantParams",
    "cylinder_kinematics",
    "cylinder_forces",
    "derivative",
    "equilibrium_state",
    "load_arm_plant_params",
    "pack_arm",
    "pack_arm_batch",
    "packed",
    "reflected_masses",
    "required_forces",
    "state_from_cylinder",
]

N_STATE = 10
#: Default moving mass of each cylinder's piston and rod [kg] (assumption: 16/10 mm x 80 mm
#: cylinder, steel rod of about 0.13 m with piston and rod eye: about 0.15 kg).
M_ROD = 0.15

Array = NDArray[np.float64]


def _default_actuator() -> EHAParams:
    return EHAParams(m=M_ROD, K=0.0)


@dataclass(config=CONFIG)
class ArmPlantParams:
    """Parameters of the coupled plant: the arm (with its payload) and one EHA per joint (SI).

    Attributes
    ----------
    arm : ArmParams
        Links, masses, payload and mounts.
    upper : EHAParams
        Upper-arm (shoulder) actuator; ``m`` is its piston-and-rod mass [kg] (default 0.15 kg),
        ``K`` must be 0 [N/m]. Other fields: Table I.
    fore : EHAParams
        Forearm (elbow) actuator, same conventions.
    """

    arm: ArmParams = Field(default_factory=ArmParams)
    upper: EHAParams = Field(default_factory=_default_actuator)
    fore: EHAParams = Field(default_factory=_default_actuator)

    @model_validator(mode="after")
    def _check(self) -> ArmPlantParams:
        for name in ("upper", "fore"):
            if getattr(self, name).K != 0.0:
                raise ValueError(
                    f"{name}.K = {getattr(self, name).K} N/m: the arm has no load spring; "
                    "use ArmPlantParams.from_eha() or set K=0"
                )
        for mount, act, name in zip(self.arm.mounts, self.actuators, ("shoulder", "elbow"), strict=True):
            lo, hi = mount.L_mid - 0.5 * act.stroke, mount.L_mid + 0.5 * act.stroke
            if not (mount.a - mount.b < lo and hi < mount.a + mount.b):
                raise ValueError(
                    f"{name} mount: the stroke's ends L = {lo:.4f}..{hi:.4f} m must lie inside the "
                    f"mount's reach ({mount.a - mount.b:.4f}, {mount.a + mount.b:.4f}) m"
                )
        return self

    @property
    def actuators(self) -> tuple[EHAParams, EHAParams]:
        """``(upper, fore)``, in joint order."""
        return (self.upper, self.fore)

    @property
    def m_rod(self) -> tuple[float, float]:
        """Pistons' and rods' moving masses ``(m_upper, m_fore)`` [kg]."""
        return (self.upper.m, self.fore.m)

    @property
    def m_payload(self) -> float:
        """Payload mass [kg]."""
        return self.arm.m_payload

    @classmethod
    def from_eha(cls, eha: EHAParams, arm: ArmParams | None = None, m_rod: float = M_ROD) -> ArmPlantParams:
        """Plant whose two actuators are ``eha`` with ``m = m_rod`` [kg] and ``K = 0``."""
        act = dataclasses.replace(eha, m=m_rod, K=0.0)
        return cls(arm=arm if arm is not None else ArmParams(), upper=act, fore=act)

    def replace(self, **changes: Any) -> ArmPlantParams:
        """Copy with fields replaced (``arm=``, ``upper=``, ``fore=``)."""
        return dataclasses.replace(self, **changes)

    def with_payload(self, m_payload: float) -> ArmPlantParams:
        """Copy with the payload mass [kg] replaced."""
        return self.replace(arm=dataclasses.replace(self.arm, m_payload=float(m_payload)))

    def with_theta(
        self, theta_upper: tuple[float, float, float, float], theta_fore: tuple[float, float, float, float]
    ) -> ArmPlantParams:
        """Copy with each actuator's ``(b, beta_e, beta_e C_tl, beta_e K_q)`` replaced."""
        return self.replace(upper=self.upper.with_theta(theta_upper), fore=self.fore.with_theta(theta_fore))

    def with_supply(self, p_s: float) -> ArmPlantParams:
        """Copy with both actuators' supply pressure [Pa] replaced."""
        return self.replace(
            upper=dataclasses.replace(self.upper, p_s=float(p_s)),
            fore=dataclasses.replace(self.fore, p_s=float(p_s)),
        )


def load_arm_plant_params(path: str | Path | Traversable = PAPER_CONFIG) -> ArmPlantParams:
    """Load the coupled plant from a YAML config (default ``configs/paper.yaml``).

    The actuators are the ``eha:`` section (Table I) with ``m`` replaced by ``arm.m_rod`` (or
    :data:`M_ROD`) and ``K = 0``; the ``arm:`` section builds :class:`ArmParams` (its optional
    key ``m_rod`` [kg] is the piston-and-rod mass). A missing file or section gives the defaults.
    """
    path = Path(path) if isinstance(path, str | os.PathLike) else path
    data = load_yaml(path) if path.is_file() else {}
    eha = params_from_dict(EHAParams, data.get("eha"), where=f"{path}:eha")
    arm_data = dict(data.get("arm") or {})
    m_rod = float(arm_data.pop("m_rod", M_ROD))
    arm_p = _arm.arm_params_from_dict(arm_data, where=f"{path}:arm")
    return ArmPlantParams.from_eha(eha, arm=arm_p, m_rod=m_rod)


def reflected_masses(plant: ArmPlantParams) -> tuple[float, float]:
    """Reflected inertia [kg] of a two-link arm at each cylinder, at mid-stroke, from ``plant``.

    ``m_i = M_ii(q_mid) / L_i'(q_mid)^2`` with ``M`` the arm's mass matrix (links, nominal payload
    and the cylinders' moving masses) and ``L_i'`` the mount's moment arm: the mass an eq. (6)
    model of cylinder ``i`` sees when the other joint is held. ``plant`` is an
    :class:`ArmPlantParams` -- pass the *nominal* one
    (``configs/paper.yaml``), never a randomized draw. The arm configs' ``m_model`` values are
    these numbers (``tests/test_controllers.py`` checks them).
    """
    arm = plant.arm
    q = np.asarray(arm.q_mid, dtype=float)
    M = _arm.mass_matrix(q, arm, plant.m_rod)
    lev = (float(_arm.mount_lever(q[0], arm.shoulder)), float(_arm.mount_lever(q[1], arm.elbow)))
    return (float(M[0, 0]) / lev[0] ** 2, float(M[1, 1]) / lev[1] ** 2)


# ---- the kernels' packed vector ------------------------------------------------------------
def pack_arm(params: ArmPlantParams, effects: PlantEffects | None = None) -> NDArray[np.float64]:
    """Flatten an :class:`ArmPlantParams` (and the bench effects, if any) into the arm kernels' vector.

    The layout is that of :mod:`ehagym.physics.arm_kernels`; ``effects`` fills the effects block
    (:func:`~ehagym.physics.effects.pack_effects`; ``None``: zeros, the plant without effects).

    Returns
    -------
    ndarray, shape (N_PARAMS_ARM,)
        The two actuators' :func:`~ehagym.physics.params.pack` vectors followed by the arm's
        constants (link lengths, mass-matrix and gravity coefficients, rod masses, both mounts'
        ``a, b, offset, L_mid``) and the joint error scales of the error-controlled stepping
        (:func:`~ehagym.physics.arm.pack_arm_body`), then the effects block.
    """
    out = pack_arm_body(params.arm, params.m_rod)
    out[0:N_PARAMS] = pack(params.upper)
    out[N_PARAMS:2 * N_PARAMS] = pack(params.fore)
    if effects is not None:
        pack_effects(effects, params.upper, out)
    return out


def pack_arm_batch(params: ArmPlantParams | list | tuple, n: int,
                   effects: PlantEffects | None = None) -> NDArray[np.float64]:
    """Packed arm parameters for a batch of ``n`` envs, shape ``(n, N_PARAMS_ARM)`` (:func:`pack_arm`)."""
    if isinstance(params, list | tuple):
        if len(params) != n:
            raise ValueError(f"got {len(params)} parameter sets for a batch of {n}")
        return np.stack([pack_arm(p, effects) for p in params])
    return np.tile(pack_arm(params, effects), (n, 1))


@functools.lru_cache(maxsize=256)
def packed(params: ArmPlantParams) -> Array:
    """The arm kernels' parameter vector of ``params`` (:func:`pack_arm`), cached."""
    return pack_arm(params)


# ---- kinematics ------------------------------------------------------------------------------
def cylinder_kinematics(x: ArrayLike, params: ArmPlantParams) -> tuple[Array, Array]:
    """Cylinder positions from mid-stroke ``y`` [m] and velocities ``y'`` [m/s], each (..., 2)."""
    x = np.asarray(x, dtype=float)
    ys, yds = [], []
    for i, mount in enumerate(params.arm.mounts):
        ell, lev, _ = _arm.mount_terms(x[..., i], mount)
        ys.append(ell - mount.L_mid)
        yds.append(lev * x[..., 2 + i])
    return np.stack(ys, axis=-1), np.stack(yds, axis=-1)


def state_from_cylinder(
    y: ArrayLike,
    yd: ArrayLike,
    p_a: ArrayLike,
    p_b: ArrayLike,
    x_v: ArrayLike,
    params: ArmPlantParams,
) -> Array:
    """Build the state (..., 10) from cylinder-space quantities, each (..., 2).

    Parameters
    ----------
    y, yd : array_like, shape (..., 2)
        Cylinder positions from mid-stroke [m] and velocities [m/s].
    p_a, p_b : array_like, shape (..., 2)
        Chamber pressures, gauge [Pa].
    x_v : array_like, shape (..., 2)
        Spool positions [m].
    params : ArmPlantParams
        Plant parameters.
    """
    y, yd, p_a, p_b, x_v = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (y, yd, p_a, p_b, x_v)))
    out = np.empty(y.shape[:-1] + (N_STATE,))
    for i, mount in enumerate(params.arm.mounts):
        q, qd, _ = _arm.joint_from_cylinder(y[..., i], yd[..., i], 0.0, mount)
        out[..., i] = q
        out[..., 2 + i] = qd
        out[..., 4 + 3 * i] = p_a[..., i]
        out[..., 5 + 3 * i] = p_b[..., i]
        out[..., 6 + 3 * i] = x_v[..., i]
    return out


def cylinder_forces(x: ArrayLike, params: ArmPlantParams) -> Array:
    """Force of each cylinder on its rod end [N], (..., 2): ``p_a A_a - p_b A_b - b y' + F_stop``."""
    x = np.asarray(x, dtype=float)
    y, yd = cylinder_kinematics(x, params)
    out = np.empty(y.shape)
    for i, act in enumerate(params.actuators):
        p_a, p_b = x[..., 4 + 3 * i], x[..., 5 + 3 * i]
        out[..., i] = (_eha.cylinder_force(p_a, p_b, yd[..., i], act)
                       + _eha.end_stop_force(y[..., i], yd[..., i], act))
    return out


# ---- right-hand side -------------------------------------------------------------------------
def derivative(x: ArrayLike, u: ArrayLike, f_tip: ArrayLike, params: ArmPlantParams) -> Array:
    """Right-hand side of the coupled plant (the compiled kernel :func:`ehagym.physics.arm_kernels.arm_rhs`).

    Each cylinder's force (eq. (4) without ``K y`` and ``F_L``) drives its joint through the
    mount; its chambers and spool follow eq. (2), (3) and (5); the rigid body gives ``q''``.

    Parameters
    ----------
    x : array_like, shape (..., 10)
        State ``[q1, q2, q1', q2', p_a1, p_b1, x_v1, p_a2, p_b2, x_v2]``
        in ``[rad, rad, rad/s, rad/s, Pa, Pa, m, Pa, Pa, m]``.
    u : array_like, shape (..., 2)
        Valve voltages [V] (clipped to ``+-u_max``).
    f_tip : array_like, shape (..., 2)
        World-frame force on the payload [N].
    params : ArmPlantParams
        Plant parameters.

    Returns
    -------
    ndarray, shape (..., 10)
        ``dx/dt``.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    f_tip = np.asarray(f_tip, dtype=float)
    if x.shape[-1:] != (N_STATE,) or u.shape[-1:] != (2,) or f_tip.shape[-1:] != (2,):
        raise ValueError(f"x, u, f_tip must have shapes (..., {N_STATE}), (..., 2), (..., 2); "
                         f"got {x.shape}, {u.shape}, {f_tip.shape}")
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], f_tip.shape[:-1])
    xs = np.ascontiguousarray(np.broadcast_to(x, shape + (N_STATE,))).reshape(-1, N_STATE)
    us = np.ascontiguousarray(np.broadcast_to(u, shape + (2,))).reshape(-1, 2)
    fs = np.ascontiguousarray(np.broadcast_to(f_tip, shape + (2,))).reshape(-1, 2)
    P = np.ascontiguousarray(np.broadcast_to(packed(params), (xs.shape[0], _kernels.N_PARAMS_ARM)))
    return _kernels.arm_rhs(xs, us, fs, P).reshape(shape + (N_STATE,))


# ---- equilibrium -----------------------------------------------------------------------------
def required_forces(
    y: ArrayLike, yd: ArrayLike, ydd: ArrayLike, params: ArmPlantParams, f_tip: ArrayLike = (0.0, 0.0)
) -> Array:
    """Cylinder forces [N], (..., 2), that move the arm along ``(y, y', y'')`` (each (..., 2)).

    Inverse dynamics: ``F_i = (M q'' + C q' + g - J^T f_tip)_i / L_i'``, the force the rod must
    deliver to the link (hydraulic force minus viscous friction).
    """
    y, yd, ydd = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (y, yd, ydd)))
    q = np.empty(y.shape)
    qd = np.empty(y.shape)
    qdd = np.empty(y.shape)
    lev = np.empty(y.shape)
    for i, mount in enumerate(params.arm.mounts):
        q[..., i], qd[..., i], qdd[..., i] = _arm.joint_from_cylinder(
            y[..., i], yd[..., i], ydd[..., i], mount
        )
        lev[..., i] = _arm.mount_lever(q[..., i], mount)
    tau = _arm.inverse_dynamics(q, qd, qdd, params.arm, params.m_rod) - _arm.tip_torque(q, f_tip, params.arm)
    return tau / lev


def _flow_balanced_pressures(
    force: Array, yd: Array, act: EHAParams, n_iter: int = 40
) -> tuple[Array, Array, Array]:
    """Pressures and spool opening at which both chambers are steady while moving at ``yd``.

    Solves ``p_a A_a - p_b A_b = force`` with ``Q_a = A_a y' + Q_leak`` and
    ``Q_b = A_b y' + Q_leak`` from one spool opening (eq. (2)-(3) with ``dp/dt = 0``), by bisection
    on ``p_a`` starting from the static solution of :func:`eha.equilibrium_pressures`; where no
    such state exists inside ``[p_r, p_s]`` the static pressures are kept and ``x_v`` balances
    the cap side only (the compiled :func:`ehagym.physics.array_kernels.flow_balance`, elementwise).
    """
    f, v = np.broadcast_arrays(np.asarray(force, dtype=float), np.asarray(yd, dtype=float))
    shape = f.shape
    flat = [np.ascontiguousarray(a).reshape(-1) for a in (f, v)]
    pa, pb, xv = _array_kernels.v_flow_balance(flat[0], flat[1], _eha.packed(act), int(n_iter))
    return pa.reshape(shape), pb.reshape(shape), xv.reshape(shape)


def equilibrium_state(
    y: ArrayLike,
    params: ArmPlantParams,
    yd: ArrayLike = 0.0,
    ydd: ArrayLike = 0.0,
    f_tip: ArrayLike = (0.0, 0.0),
) -> Array:
    """State (..., 10) on a cylinder-space motion with the pressures that motion needs.

    Parameters
    ----------
    y, yd, ydd : array_like, shape (..., 2), or scalars (the same for both cylinders)
        Cylinder positions from mid-stroke [m], velocities [m/s] and accelerations [m/s^2].
    params : ArmPlantParams
        Plant parameters.
    f_tip : array_like, shape (..., 2)
        World-frame force on the payload [N].

    Returns
    -------
    ndarray, shape (..., 10)
        Joint angles and rates from the mounts; chamber pressures whose hydraulic force
        ``p_a A_a - p_b A_b`` equals the inverse-dynamics force plus ``b y'``; the spool opening
        at which both chambers' flows balance (so ``dp/dt = 0``; at rest this is the static
        leakage balance of :func:`ehagym.physics.eha.equilibrium_state`). The returned state's
        joint accelerations equal the requested ``y''`` mapped to joint space.
    """
    y, yd, ydd = (np.asarray(a, dtype=float) for a in (y, yd, ydd))
    for a in (y, yd, ydd):
        if a.ndim and a.shape[-1] != 2:
            raise ValueError(f"y, yd, ydd must have shape (..., 2) or be scalars (got {a.shape})")
    y, yd, ydd = (a if a.ndim else np.full(2, float(a)) for a in (y, yd, ydd))
    y, yd, ydd = np.broadcast_arrays(y, yd, ydd)
    force = required_forces(y, yd, ydd, params, f_tip)
    p_a = np.empty(y.shape)
    p_b = np.empty(y.shape)
    x_v = np.empty(y.shape)
    for i, act in enumerate(params.actuators):
        hyd = force[..., i] + act.b * yd[..., i]
        p_a[..., i], p_b[..., i], x_v[..., i] = _flow_balanced_pressures(hyd, yd[..., i], act)
    return state_from_cylinder(y, yd, p_a, p_b, x_v, params)

