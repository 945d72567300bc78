"""Sensor models of the bench: joint encoder, pressure-sensor noise, velocity by filtered differentiation.

Each model is switchable and **off by default** (ideal sensors: the measured signals equal the
true ones). The environments put the measured signals in the observation and the true ones in
``info`` (``info["measured"]`` holds the measured SI values too).

Encoder (``encoder=True``)
    The paper's relative joint encoder, ``encoder_bits = 8``: a resolution of ``360 deg / 2^8 =
    1.406 deg`` per count. The joint angle is quantized to the nearest count of a grid whose phase
    is drawn uniformly per episode (where the encoder was zeroed), so the angle error is uniform in
    ``+-res / 2``; the quantized angle is then mapped to cylinder position through the mount
    ``y = L(q) - L(q_mid)``. With the paper's shoulder mount (``a_1 = 0.322 m``, ``b_1 = 0.045 m``)
    one count is 0.7-1.1 mm of cylinder travel over the stroke (the size of ``k_c1``). The single
    EHA has no joint; its encoder is modelled on the same shoulder mount (a virtual joint with
    mid-stroke at ``phi = 0``).
Pressure sensors (``pressure_noise=True``)
    Additive white Gaussian noise of standard deviation ``pressure_noise_std`` on each chamber
    pressure (default 0.5 bar; assumption: a 350 bar gauge sensor, MEAS M3041, at about 0.15 % of
    full scale), optionally quantized to ``pressure_resolution`` [Pa].
Velocity (``velocity_filter=True``)
    The measured velocity is the backward difference of the measured position, low-pass filtered
    by a first-order filter of cutoff ``velocity_cutoff`` [Hz], discretized exactly at the control
    period (``v_k = v_{k-1} + alpha (dy_k / dt - v_{k-1})``, ``alpha = 1 - exp(-2 pi f_c dt)``).
    The filter starts at the true initial velocity (a sensor that was running before the episode).
    Off: the true velocity (plus nothing).

Randomness comes only from a per-episode generator ``numpy.random.default_rng(sensor_seed)``,
with ``sensor_seed`` drawn from the environment's ``np_random`` at reset and stored in the episode
record, so an episode replays with the same noise. The bank is batched over envs (shape
``(N, n_actuators)``); pressure noise is drawn in blocks per env, so a batch of N and N single
environments produce the same numbers.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from pydantic.dataclasses import dataclass

from ehagym.physics.arm import TriangleMount
from ehagym.physics.arm_equations import _mount
from ehagym.physics.jit import njit as _njit
from ehagym.physics.params import CONFIG, params_from_dict

__all__ = ["PRESETS", "SensorBank", "SensorConfig", "sensor_config", "EHA_ENCODER_MOUNT"]

Array = NDArray[np.float64]

#: Virtual joint of the single EHA's encoder: the paper's shoulder mount, mid-stroke at ``phi = 0``.
EHA_ENCODER_MOUNT = TriangleMount(a=0.322, b=0.045, phi_mid=0.0, q_mid=0.0)

#: Noise samples drawn at a time per env (blocks keep the per-step cost low).
_BLOCK = 256


@dataclass(config=CONFIG)
class SensorConfig:
    """Which sensor models are on, and their settings (all off by default: ideal sensors).

    Attributes
    ----------
    encoder : bool
        Quantize the joint angle with the relative encoder.
    encoder_bits : int
        Encoder resolution in bits per revolution [-] (paper: 8, i.e. 1.406 deg per count).
    pressure_noise : bool
        Add Gaussian noise to the chamber pressures.
    pressure_noise_std : float
        Standard deviation of the pressure noise [Pa] (default 5e4 Pa = 0.5 bar).
    pressure_resolution : float
        Quantization step of the pressure reading [Pa] (0: none).
    velocity_filter : bool
        Measure the velocity by filtered differentiation of the measured position.
    velocity_cutoff : float
        Cutoff frequency of the differentiation filter [Hz] (default 30 Hz).
    """

    encoder: bool = False
    encoder_bits: Annotated[int, Field(ge=1, le=32, description="encoder bits per revolution [-]")] = 8
    pressure_noise: bool = False
    pressure_noise_std: Annotated[
        float, Field(ge=0.0, allow_inf_nan=False, description="pressure noise std [Pa]")
    ] = 5e4
    pressure_resolution: Annotated[
        float, Field(ge=0.0, allow_inf_nan=False, description="pressure quantization step [Pa]")
    ] = 0.0
    velocity_filter: bool = False
    velocity_cutoff: Annotated[
        float, Field(gt=0.0, allow_inf_nan=False, description="differentiation filter cutoff [Hz]")
    ] = 30.0

    @property
    def encoder_resolution(self) -> float:
        """Angle per encoder count [rad]."""
        return 2.0 * math.pi / 2 ** int(self.encoder_bits)

    @property
    def ideal(self) -> bool:
        """True when every model is off (measured == true)."""
        return not (self.encoder or self.pressure_noise or self.velocity_filter)

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form."""
        return dataclasses.asdict(self)


#: Named sensor settings: ``"ideal"`` (default), ``"encoder8bit"`` (the bench's position and
#: velocity measurement: 8-bit encoder, velocity by filtered differentiation) and ``"bench"``
#: (``"encoder8bit"`` plus pressure-sensor noise).
PRESETS: dict[str, SensorConfig] = {
    "ideal": SensorConfig(),
    "encoder8bit": SensorConfig(encoder=True, velocity_filter=True),
    "bench": SensorConfig(encoder=True, velocity_filter=True, pressure_noise=True),
}


def sensor_config(spec: None | str | dict[str, Any] | SensorConfig) -> SensorConfig:
    """Build a :class:`SensorConfig` from ``None`` (ideal), a preset name, a dict of fields or a config.

    Raises
    ------
    ValueError
        On an unknown preset name or key (the valid ones are listed).
    """
    if spec is None:
        return SensorConfig()
    if isinstance(spec, SensorConfig):
        return spec
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise ValueError(f"unknown sensors preset {spec!r}; choose one of {sorted(PRESETS)}")
        return PRESETS[spec]
    if isinstance(spec, dict):
        return params_from_dict(SensorConfig, spec, where="sensors")
    raise ValueError(
        f"sensors must be None, a preset name, a dict or a SensorConfig, got {type(spec).__name__}"
    )


@_njit(inline=True)
def encoder_position(y: float, q: float, joint: bool, phase: float, res: float, a: float, b: float,
                     off: float, l_mid: float) -> float:
    """Measured cylinder position [m] of the encoder model (the one implementation, compiled).

    The joint angle (``q`` [rad] when ``joint``, else the mount's inverse map of ``y`` [m] on its
    working branch, clipped to the reach) is rounded to the nearest count of the grid of
    resolution ``res`` [rad] shifted by ``phase`` counts, then mapped back through the mount
    ``y = L(q) - L(q_mid)`` (mount ``a, b`` [m], ``offset`` [rad], ``L_mid`` [m]).
    """
    if joint:
        qi = q
    else:
        ell = l_mid + y
        s = (ell * ell - a * a - b * b) / (2.0 * a * b)
        qi = math.asin(min(max(s, -1.0), 1.0)) - off
    q_meas = res * (np.rint(qi / res + phase) - phase)
    return _mount(q_meas, a, b, off)[0] - l_mid


@_njit()
def _positions(y: Array, q: Array, joint: bool, phase: Array, res: float, mounts: Array) -> Array:
    """:func:`encoder_position` over ``(n, n_act)`` arrays; ``mounts`` rows ``(a, b, offset, L_mid)``."""
    out = np.empty(y.shape)
    for i in range(y.shape[0]):
        for j in range(y.shape[1]):
            m = mounts[j]
            out[i, j] = encoder_position(y[i, j], q[i, j], joint, phase[i, j], res, m[0], m[1], m[2], m[3])
    return out


def mount_table(mounts: Sequence[TriangleMount]) -> Array:
    """Rows ``(a, b, offset, L_mid)`` of each mount, shape ``(n_act, 4)`` (the kernels' layout)."""
    return np.array([[m.a, m.b, m.offset, m.L_mid] for m in mounts], dtype=float)


class SensorBank:
    """Batched sensors of ``n_envs`` environments with ``n_actuators`` actuators each.

    Parameters
    ----------
    config : SensorConfig
        The sensor models.
    n_envs, n_actuators : int
        Batch size and actuators per env.
    dt : float
        Control (sampling) period [s].
    mounts : sequence of TriangleMount
        Mount of each actuator's joint, used to map the quantized joint angle to cylinder position.
    """

    def __init__(
        self, config: SensorConfig, n_envs: int, n_actuators: int, dt: float, mounts: Sequence[TriangleMount]
    ) -> None:
        if len(mounts) != n_actuators:
            raise ValueError(f"need one mount per actuator ({n_actuators}), got {len(mounts)}")
        self.config = config
        self.n_envs = n_envs
        self.n_actuators = n_actuators
        self.dt = float(dt)
        self.mounts = tuple(mounts)
        #: The mounts as kernel rows ``(a, b, offset, L_mid)`` (:func:`mount_table`).
        self.mount_rows = mount_table(self.mounts)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * config.velocity_cutoff * self.dt)
        shape = (n_envs, n_actuators)
        self._rngs: list[np.random.Generator | None] = [None] * n_envs
        self._phase = np.zeros(shape)
        self._y_prev = np.zeros(shape)
        self._v = np.zeros(shape)
        self._noise = np.zeros((n_envs, _BLOCK, 2 * n_actuators))
        self._noise_i = np.full(n_envs, _BLOCK, dtype=np.int64)

    # ---- episode start -----------------------------------------------------------------------
    def reset(self, env: int, sensor_seed: int, y: Array, ydot: Array, q: Array | None = None) -> None:
        """Start an episode of env ``env`` with its seed and true initial position/velocity/joint angle."""
        rng = np.random.default_rng(int(sensor_seed))
        self._rngs[env] = rng
        self._phase[env] = rng.uniform(0.0, 1.0, size=self.n_actuators)
        self._noise_i[env] = _BLOCK
        y = np.asarray(y, dtype=float)
        self._y_prev[env] = self._position(
            y[None], None if q is None else np.asarray(q)[None], np.array([env])
        )[0]
        self._v[env] = ydot

    # ---- measurement -------------------------------------------------------------------------
    def _position(self, y: Array, q: Array | None, envs: Array) -> Array:
        if not self.config.encoder:
            return y.copy()
        y = np.ascontiguousarray(y, dtype=float)
        qq = y if q is None else np.ascontiguousarray(q, dtype=float)
        return _positions(y, qq, q is not None, np.ascontiguousarray(self._phase[envs]),
                          float(self.config.encoder_resolution), self.mount_rows)

    def draw_noise(self, envs: Array) -> Array:
        """The next standard-normal pressure-noise samples of ``envs``, ``(n, 2 n_act)`` (p_a, then p_b)."""
        return self._draw_noise(envs)

    def _draw_noise(self, envs: Array) -> Array:
        idx = self._noise_i[envs]
        for j in np.flatnonzero(idx >= _BLOCK):
            e = int(envs[j])
            rng = self._rngs[e]
            if rng is None:
                raise RuntimeError(f"sensor bank: env {e} was never reset")
            self._noise[e] = rng.standard_normal((_BLOCK, 2 * self.n_actuators))
            self._noise_i[e] = 0
        idx = self._noise_i[envs]
        out = self._noise[envs, idx]
        self._noise_i[envs] = idx + 1
        return out

    def measure(
        self,
        y: Array,
        ydot: Array,
        p_a: Array,
        p_b: Array,
        q: Array | None = None,
        envs: Array | None = None,
        advance: bool = True,
    ) -> dict[str, Array]:
        """Measured signals of the envs ``envs`` (default all) from their true values, each ``(n, n_act)``.

        Parameters
        ----------
        y, ydot : ndarray
            True cylinder positions [m] and velocities [m/s].
        p_a, p_b : ndarray
            True chamber pressures [Pa].
        q : ndarray or None
            True joint angles [rad] (the arm); ``None`` maps ``y`` through the mount (single EHA).
        envs : ndarray of int or None
            Which envs of the bank these rows belong to.
        advance : bool
            Update the differentiation filter (one control period elapsed). ``False`` is used at
            reset, where the filter keeps its initial value.

        Returns
        -------
        dict
            ``y`` [m], ``ydot`` [m/s], ``p_a``, ``p_b`` [Pa].
        """
        cfg = self.config
        if envs is None:
            envs = np.arange(self.n_envs)
        if cfg.ideal:
            return {"y": y.copy(), "ydot": ydot.copy(), "p_a": p_a.copy(), "p_b": p_b.copy()}
        y_m = self._position(y, q, envs)
        if cfg.velocity_filter:
            if advance:
                raw = (y_m - self._y_prev[envs]) / self.dt
                self._v[envs] += self.alpha * (raw - self._v[envs])
            v_m = self._v[envs].copy()
        else:
            v_m = ydot.copy()
        self._y_prev[envs] = y_m
        if cfg.pressure_noise:
            noise = self._draw_noise(envs) * cfg.pressure_noise_std
            n = self.n_actuators
            pa_m = p_a + noise[:, :n]
            pb_m = p_b + noise[:, n:]
        else:
            pa_m, pb_m = p_a.copy(), p_b.copy()
        if cfg.pressure_resolution > 0.0:
            r = cfg.pressure_resolution
            pa_m = r * np.round(pa_m / r)
            pb_m = r * np.round(pb_m / r)
        return {"y": y_m, "ydot": v_m, "p_a": pa_m, "p_b": pb_m}
