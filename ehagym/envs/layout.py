"""Observation layout shared by the environments, the controllers and the residual policies.

The observation is a flat ``float32`` vector, actuator-major: for each actuator ``i`` (0 = the
single EHA or the upper arm, 1 = the forearm) the :data:`FIELDS` below, each divided by its
scale. Nominal tracking keeps every entry within +-3; the Box bounds are ``+-HIGH`` (scaled) and
entries beyond them are clipped (the env counts them in ``info["n_clipped_obs"]``).

=====  =========  =========================================  ======  =======  ======
index  name       meaning                                    unit    scale    bound
=====  =========  =========================================  ======  =======  ======
0      y          cylinder position (measured), 0 = mid      m       0.02     2.5
1      ydot       cylinder velocity (measured)               m/s     0.1      20
2      p_a        cap-side chamber pressure (measured),gauge Pa      2e6      10
3      p_b        rod-side chamber pressure (measured),gauge Pa      2e6      10
4      x_v        spool position (measured)                  m       7.9e-3   1.5
5      y_d        reference position                         m       0.02     2.5
6      yd_1       reference velocity                         m/s     0.1      20
7      yd_2       reference acceleration                     m/s^2   1        50
8      yd_3       reference jerk                             m/s^3   10       50
9      yd_4       reference snap                             m/s^4   100      50
10     e          tracking error y - y_d (measured)          m       1e-3     100
11     u_prev     previous applied action (normalized)       -       1        1
=====  =========  =========================================  ======  =======  ======
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["FIELDS", "N_FIELDS", "SCALE", "HIGH", "encode", "decode", "index", "obs_high"]

#: (name, description, unit, scale, bound in scaled units)
FIELDS: tuple[tuple[str, str, str, float, float], ...] = (
    ("y", "cylinder position (measured), 0 = mid-stroke", "m", 0.02, 2.5),
    ("ydot", "cylinder velocity (measured)", "m/s", 0.1, 20.0),
    ("p_a", "cap-side chamber pressure (measured), gauge", "Pa", 2e6, 10.0),
    ("p_b", "rod-side chamber pressure (measured), gauge", "Pa", 2e6, 10.0),
    ("x_v", "spool position (measured)", "m", 7.9e-3, 1.5),
    ("y_d", "reference position", "m", 0.02, 2.5),
    ("yd_1", "reference velocity", "m/s", 0.1, 20.0),
    ("yd_2", "reference acceleration", "m/s^2", 1.0, 50.0),
    ("yd_3", "reference jerk", "m/s^3", 10.0, 50.0),
    ("yd_4", "reference snap", "m/s^4", 100.0, 50.0),
    ("e", "tracking error y - y_d (measured)", "m", 1e-3, 100.0),
    ("u_prev", "previous applied action (normalized valve command)", "-", 1.0, 1.0),
)
N_FIELDS = len(FIELDS)
NAMES = tuple(f[0] for f in FIELDS)
SCALE = np.array([f[3] for f in FIELDS])
HIGH = np.array([f[4] for f in FIELDS])


def index(name: str, actuator: int = 0) -> int:
    """Index of field ``name`` of ``actuator`` in the flat observation."""
    return actuator * N_FIELDS + NAMES.index(name)


def obs_high(n_actuators: int) -> NDArray[np.float32]:
    """Upper bound of the observation Box (the lower bound is its negative)."""
    return np.tile(HIGH, n_actuators).astype(np.float32)


def encode(values: dict[str, NDArray[np.float64]], n_actuators: int) -> NDArray[np.float64]:
    """Scale SI values ``{name: array (..., n_actuators)}`` into the flat layout (float64, unclipped)."""
    cols = [np.asarray(values[name], dtype=float) / SCALE[j] for j, name in enumerate(NAMES)]
    stacked = np.stack(cols, axis=-1)  # (..., n_act, N_FIELDS)
    return stacked.reshape(stacked.shape[:-2] + (n_actuators * N_FIELDS,))


def decode(obs: NDArray, n_actuators: int) -> dict[str, NDArray[np.float64]]:
    """Inverse of :func:`encode`: ``{name: SI array (..., n_actuators)}``."""
    obs = np.asarray(obs, dtype=float)
    per = obs.reshape(obs.shape[:-1] + (n_actuators, N_FIELDS)) * SCALE
    return {name: per[..., j] for j, name in enumerate(NAMES)}
