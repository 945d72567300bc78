"""Physical parameters as frozen, validated dataclasses (SI units), and YAML loading.

Every field carries its unit in its description and its physical range as a constraint. Building a
parameter set with a value outside its range, of the wrong type, or with an unknown key raises
:class:`ParameterError` naming the key and the allowed range.

Pressures are **gauge** pressures (Pa above atmosphere) throughout the package.
"""

from __future__ import annotations

import dataclasses
import math
import os
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import ConfigDict, Field, ValidationError, model_validator
from pydantic.dataclasses import dataclass

from ehagym.configs import config_file
from ehagym.physics.eha_kernels import (
    I_AA,
    I_AB,
    I_B,
    I_BETA,
    I_CSTOP,
    I_CTL,
    I_DPCR,
    I_HALF,
    I_K,
    I_KQ,
    I_KSTOP,
    I_KSV,
    I_M,
    I_PCAV,
    I_PR,
    I_PS,
    I_PVAP,
    I_TSV,
    I_UMAX,
    I_V0A,
    I_V0B,
    I_XVMAX,
    N_PARAMS,
)

__all__ = [
    "CONFIG",
    "EHAParams",
    "ParameterError",
    "SpecError",
    "PAPER_CONFIG",
    "bounded_field",
    "load_yaml",
    "pack",
    "pack_batch",
    "params_from_dict",
]

#: The shipped paper config (Table I + assumptions; ``configs/paper.yaml`` in the repository).
PAPER_CONFIG: Traversable = config_file("paper.yaml")

#: The pydantic config of every settings model and dataclass of the package (parameters, scenario
#: specs, controller configs): unknown keys and bad types are errors, instances are immutable.
CONFIG = ConfigDict(extra="forbid", frozen=True, strict=False, validate_assignment=True)


class SpecError(ValueError):
    """A setting is unknown, of the wrong type, or out of its range (the message names the field).

    The one error type of bad settings: parameters, scenario specs, ``--set`` overrides and
    configuration files.
    """


#: The same error type under the name the parameter modules use.
ParameterError = SpecError


def bounded_field(
    default: float, lo: float | None, hi: float | None, doc: str, *, open_lo: bool = True
) -> Any:
    """Build a constrained float field with its unit and physical range in the description."""
    kw: dict[str, float] = {}
    if lo is not None:
        kw["gt" if open_lo else "ge"] = lo
    if hi is not None:
        kw["le"] = hi
    return Field(default=default, description=doc, **kw)


_f = bounded_field


def field_bounds(cls: type, name: str) -> tuple[float, float, bool, bool]:
    """``(low, high, low_open, high_open)``: the allowed range of field ``name`` of the class ``cls``."""
    lo, hi, lo_open, hi_open = -math.inf, math.inf, True, True
    for m in cls.__pydantic_fields__[name].metadata:  # type: ignore[attr-defined]
        if hasattr(m, "gt") or hasattr(m, "ge"):
            lo, lo_open = float(getattr(m, "gt", getattr(m, "ge", lo))), hasattr(m, "gt")
        if hasattr(m, "lt") or hasattr(m, "le"):
            hi, hi_open = float(getattr(m, "lt", getattr(m, "le", hi))), hasattr(m, "lt")
    return lo, hi, lo_open, hi_open


def valid_range(cls: type, name: str) -> str:
    """The allowed range of the field ``name`` of ``cls`` as text (:func:`field_bounds`).

    >>> valid_range(EHAParams, "p_s")
    '(0.0, 100000000.0]'
    """
    lo, hi, lo_open, hi_open = field_bounds(cls, name)
    return f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"


def in_range(cls: type, name: str, value: float) -> bool:
    """Whether ``value`` lies in the allowed range of the field ``name`` of ``cls``."""
    lo, hi, lo_open, hi_open = field_bounds(cls, name)
    return (lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)


@dataclass(config=CONFIG)
class EHAParams:
    """Parameters of one single-rod electrohydraulic actuator, eq. (6), Table I defaults (SI).

    Attributes
    ----------
    m : float
        Moving mass driven by the piston [kg] (Table I ``m_1f`` = 3.511 kg for the single EHA).
    K : float
        Load spring stiffness [N/m] (Table I: 1000 N/m).
    b : float
        Viscous damping coefficient [N s/m] (Table I nominal 2200; theta_1 in [1500, 3000]).
    A_a : float
        Cap-side (non-rod) piston area [m^2] (Table I: 2.01 cm^2).
    A_b : float
        Rod-side annulus area [m^2] (Table I: 1.25 cm^2).
    V_t : float
        Total control volume of both chambers at mid-stroke [m^3] (Table I: 3.417e-5 m^3).
    beta_e : float
        Effective bulk modulus [Pa] (Table I nominal 2.2e8; theta_2 in [2e8, 3e8]).
    C_tl : float
        Total (internal) leakage coefficient [m^3/(s Pa)] (Table I: 2.5e-11).
    C_d : float
        Valve discharge coefficient [-] (Table I: 0.62).
    w : float
        Valve area gradient [m] (Table I: 0.024 m).
    rho : float
        Oil density [kg/m^3] (Table I: 800).
    K_sv : float
        Servo-valve gain [m/V] (Table I: 7.9e-4 m/V).
    T_sv : float
        Servo-valve time constant [s] (Table I: 12 ms).
    x_vmax : float
        Spool travel limit [m] (Table I: 7.9 mm).
    u_max : float
        Valve input voltage limit [V] (+-10 V).
    p_s : float
        Supply pressure, gauge [Pa] (Table I: 40 bar).
    p_r : float
        Return pressure, gauge [Pa] (Table I: 2 bar).
    stroke : float
        Physical cylinder stroke [m] (Hoerbiger LB6-1610-0080: 80 mm); end stops at +-stroke/2.
    L_max : float
        Usable stroke window [m] (Table I: 58 mm); references stay within +-L_max/2.
    dp_cr : float
        Laminar-transition pressure drop of the regularized orifice [Pa] (assumption: 0.1 bar).
    p_vap : float
        Gauge pressure at which the oil's effective bulk modulus vanishes (cavitation floor) [Pa]
        (assumption: -1 bar gauge, i.e. about absolute vacuum).
    p_cav : float
        Gauge pressure below which the bulk modulus starts to drop linearly to ``p_vap`` [Pa]
        (assumption: 0 bar gauge).
    k_stop : float
        End-stop contact stiffness [N/m] (assumption: 2e7 N/m).
    c_stop : float
        End-stop contact damping [N s/m] (assumption: 2e4 N s/m).
    """

    m: Annotated[float, _f(3.511, 0.0, 1e4, "moving mass [kg]")] = 3.511
    K: Annotated[float, _f(1000.0, 0.0, 1e8, "load spring stiffness [N/m]", open_lo=False)] = 1000.0
    b: Annotated[float, _f(2200.0, 0.0, 1e6, "viscous damping [N s/m]", open_lo=False)] = 2200.0
    A_a: Annotated[float, _f(2.01e-4, 0.0, 1.0, "cap-side area [m^2]")] = 2.01e-4
    A_b: Annotated[float, _f(1.25e-4, 0.0, 1.0, "rod-side area [m^2]")] = 1.25e-4
    V_t: Annotated[float, _f(3.417e-5, 0.0, 1.0, "total chamber volume [m^3]")] = 3.417e-5
    beta_e: Annotated[float, _f(2.2e8, 1e6, 3e9, "bulk modulus [Pa]")] = 2.2e8
    C_tl: Annotated[
        float, _f(2.5e-11, 0.0, 1e-8, "leakage coefficient [m^3/(s Pa)]", open_lo=False)
    ] = 2.5e-11
    C_d: Annotated[float, _f(0.62, 0.0, 1.0, "discharge coefficient [-]")] = 0.62
    w: Annotated[float, _f(0.024, 0.0, 1.0, "area gradient [m]")] = 0.024
    rho: Annotated[float, _f(800.0, 100.0, 2000.0, "oil density [kg/m^3]")] = 800.0
    K_sv: Annotated[float, _f(7.9e-4, 0.0, 1.0, "servo-valve gain [m/V]")] = 7.9e-4
    T_sv: Annotated[float, _f(0.012, 0.0, 10.0, "servo-valve time constant [s]")] = 0.012
    x_vmax: Annotated[float, _f(7.9e-3, 0.0, 1.0, "spool travel limit [m]")] = 7.9e-3
    u_max: Annotated[float, _f(10.0, 0.0, 1e3, "valve voltage limit [V]")] = 10.0
    p_s: Annotated[float, _f(40e5, 0.0, 1e8, "supply pressure, gauge [Pa]")] = 40e5
    p_r: Annotated[float, _f(2e5, -1e5, 1e8, "return pressure, gauge [Pa]", open_lo=False)] = 2e5
    stroke: Annotated[float, _f(0.080, 0.0, 10.0, "physical stroke [m]")] = 0.080
    L_max: Annotated[float, _f(0.058, 0.0, 10.0, "usable stroke window [m]")] = 0.058
    dp_cr: Annotated[float, _f(1e4, 0.0, 1e6, "laminar transition pressure [Pa]")] = 1e4
    p_vap: Annotated[float, _f(-1e5, -1.01325e5, 0.0, "cavitation floor, gauge [Pa]", open_lo=False)] = -1e5
    p_cav: Annotated[float, _f(0.0, -1.01325e5, 1e7, "cavitation knee, gauge [Pa]", open_lo=False)] = 0.0
    k_stop: Annotated[float, _f(2e7, 0.0, 1e12, "end-stop stiffness [N/m]")] = 2e7
    c_stop: Annotated[float, _f(2e4, 0.0, 1e9, "end-stop damping [N s/m]", open_lo=False)] = 2e4

    @model_validator(mode="after")
    def _cross_checks(self) -> EHAParams:
        if not self.p_r < self.p_s:
            raise ValueError(f"p_r must be < p_s (got p_r={self.p_r} Pa, p_s={self.p_s} Pa)")
        if not self.A_b < self.A_a:
            raise ValueError(f"A_b must be < A_a for a single-rod cylinder (got {self.A_b} >= {self.A_a})")
        if not self.p_vap < self.p_cav <= self.p_r:
            raise ValueError(
                f"need p_vap < p_cav <= p_r (got p_vap={self.p_vap}, p_cav={self.p_cav}, p_r={self.p_r})"
            )
        if not self.L_max <= self.stroke:
            raise ValueError(f"L_max must be <= stroke (got L_max={self.L_max} m, stroke={self.stroke} m)")
        if self.V_dead <= 0.0:
            raise ValueError(
                f"V_t={self.V_t} m^3 is smaller than the swept volume at mid-stroke "
                f"{(self.A_a + self.A_b) * self.stroke / 2} m^3"
            )
        return self

    # ---- derived quantities (never stored) -------------------------------------------------
    @property
    def v(self) -> float:
        """Area ratio ``v = A_b / A_a`` [-] (paper's upsilon)."""
        return self.A_b / self.A_a

    @property
    def V_dead(self) -> float:
        """Dead volume of each side (lines, ports, cylinder ends) [m^3].

        ``V_t`` is read as the total of both chambers at mid-stroke; the swept half-volumes
        ``A_a*stroke/2`` and ``A_b*stroke/2`` are taken out and the rest is split equally
        between the two sides (the valve ports and lines are alike on both sides).
        """
        return 0.5 * (self.V_t - (self.A_a + self.A_b) * self.stroke / 2.0)

    @property
    def V_0a(self) -> float:
        """Cap-side chamber volume at mid-stroke ``y = 0`` [m^3]."""
        return self.V_dead + self.A_a * self.stroke / 2.0

    @property
    def V_0b(self) -> float:
        """Rod-side chamber volume at mid-stroke ``y = 0`` [m^3]."""
        return self.V_dead + self.A_b * self.stroke / 2.0

    @property
    def K_q(self) -> float:
        """Orifice flow gain ``C_d w sqrt(2/rho)`` [m^2/(s sqrt(Pa))]."""
        return self.C_d * self.w * math.sqrt(2.0 / self.rho)

    @property
    def theta(self) -> tuple[float, float, float, float]:
        """The paper's four uncertain parameters ``(b, beta_e, beta_e C_tl, beta_e K_q)``."""
        return (self.b, self.beta_e, self.beta_e * self.C_tl, self.beta_e * self.K_q)

    @property
    def x3bar_bounds(self) -> tuple[float, float]:
        """Remark 4 bounds of the load pressure ``p_a - v p_b``: ``(p_r - v p_s, p_s - v p_r)`` [Pa]."""
        return (self.p_r - self.v * self.p_s, self.p_s - self.v * self.p_r)

    def with_theta(self, theta: tuple[float, float, float, float]) -> EHAParams:
        """Return a copy whose ``(b, beta_e, beta_e C_tl, beta_e K_q)`` equal ``theta``."""
        b, beta, th3, th4 = (float(t) for t in theta)
        C_d = th4 / (beta * self.w * math.sqrt(2.0 / self.rho))
        return dataclasses.replace(self, b=b, beta_e=beta, C_tl=th3 / beta, C_d=C_d)


# ---- the kernels' parameter vector ---------------------------------------------------------------
def pack(params: EHAParams) -> NDArray[np.float64]:
    """Flatten an :class:`EHAParams` into the kernels' parameter vector (derived values included).

    The layout is that of :mod:`ehagym.physics.eha_kernels` (its indices ``I_*``).

    Parameters
    ----------
    params : EHAParams
        Plant parameters.

    Returns
    -------
    ndarray, shape (N_PARAMS,)
        ``[m, K, b, A_a, A_b, beta_e, C_tl, K_q, K_sv, T_sv, x_vmax, u_max, p_s, p_r, stroke/2,
        dp_cr, p_vap, p_cav, k_stop, c_stop, V_0a, V_0b]`` in SI.
    """
    p = params
    out = np.empty(N_PARAMS)
    out[I_M], out[I_K], out[I_B], out[I_AA], out[I_AB] = p.m, p.K, p.b, p.A_a, p.A_b
    out[I_BETA], out[I_CTL], out[I_KQ], out[I_KSV], out[I_TSV] = p.beta_e, p.C_tl, p.K_q, p.K_sv, p.T_sv
    out[I_XVMAX], out[I_UMAX], out[I_PS], out[I_PR] = p.x_vmax, p.u_max, p.p_s, p.p_r
    out[I_HALF], out[I_DPCR], out[I_PVAP], out[I_PCAV] = 0.5 * p.stroke, p.dp_cr, p.p_vap, p.p_cav
    out[I_KSTOP], out[I_CSTOP], out[I_V0A], out[I_V0B] = p.k_stop, p.c_stop, p.V_0a, p.V_0b
    return out


def pack_batch(params: EHAParams | list[EHAParams] | tuple[EHAParams, ...], n: int) -> NDArray[np.float64]:
    """Packed parameters for a batch of ``n`` envs, shape ``(n, N_PARAMS)``.

    ``params`` is one parameter set (repeated for every env) or a sequence of ``n`` of them.
    """
    if isinstance(params, EHAParams):
        return np.tile(pack(params), (n, 1))
    if len(params) != n:
        raise ValueError(f"got {len(params)} parameter sets for a batch of {n}")
    return np.stack([pack(p) for p in params])


def _format_validation_error(cls_name: str, err: ValidationError) -> str:
    lines = [f"invalid {cls_name}:"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(model)"
        if e["type"] == "value_error":  # a validator's own message names the value and its range
            lines.append(f"  {loc}: {e['msg'].removeprefix('Value error, ')}")
            continue
        ctx = {k: v for k, v in (e.get("ctx") or {}).items() if k != "error"}
        rng = " (allowed: " + ", ".join(f"{k} {v}" for k, v in ctx.items()) + ")" if ctx else ""
        lines.append(f"  {loc}: {e['msg']}; got {e.get('input')!r}{rng}")
    return "\n".join(lines)


def params_from_dict(cls: type, data: dict[str, Any] | None, *, where: str = "") -> Any:
    """Build the parameter dataclass ``cls`` from a mapping, with clear errors.

    Parameters
    ----------
    cls : type
        A parameter dataclass of this package (for example :class:`EHAParams`).
    data : dict or None
        Field values; missing fields take their defaults.
    where : str
        Prefix naming the config section in error messages.

    Raises
    ------
    ParameterError
        On an unknown key (the valid keys are listed), a wrong type or an out-of-range value.
    """
    data = dict(data or {})
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ParameterError(
            f"{where or cls.__name__}: unknown key(s) {unknown}; valid keys are {names}"
        )
    try:
        return cls(**data)
    except ValidationError as err:
        raise ParameterError(_format_validation_error(where or cls.__name__, err)) from None


def yaml_error(path: Any, err: yaml.YAMLError) -> ParameterError:
    """The one-line error of a malformed YAML file: the file, the line and column, what is wrong."""
    mark = getattr(err, "problem_mark", None)
    where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
    what = getattr(err, "problem", None) or str(err).splitlines()[0]
    return ParameterError(f"{path}{where}: not valid YAML ({what})")


def load_yaml(path: str | Path | Traversable) -> dict[str, Any]:
    """Read a YAML mapping from ``path``, a file path or a shipped config (a clear error if not a mapping).

    Raises
    ------
    ParameterError
        If the file is not valid YAML (:func:`yaml_error`) or its top level is not a mapping.
    """
    res = Path(path) if isinstance(path, str | os.PathLike) else path
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's parser, the same safe constructor
    try:
        data = yaml.load(res.read_text(encoding="utf-8"), Loader=loader)
    except yaml.YAMLError as err:
        raise yaml_error(path, err) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParameterError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def load_eha_params(path: str | Path | Traversable = PAPER_CONFIG, section: str = "eha") -> EHAParams:
    """Load :class:`EHAParams` from the ``section`` of a YAML file (default ``configs/paper.yaml``)."""
    data = load_yaml(path)
    return params_from_dict(EHAParams, data.get(section), where=f"{path}:{section}")
