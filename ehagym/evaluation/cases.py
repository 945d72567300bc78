"""Reference cases shared by the controller studies (``benchmarks/``) and the tests: env arguments.

Every case is a set of keyword arguments of an env, run through the one episode loop
(:func:`ehagym.evaluation.episode.run_controller`).

``ehagym/EHA-v0`` (:data:`EHA_ENV_ID`), :func:`eha_case`: the paper's scenario as the
single-EHA controller studies run it: the paper's sine ``y_d = 29 sin(1.4 pi t)`` mm and load
``F_L = 300 + 100 sin(2 pi t)`` N (the env's defaults), Table I plant, ideal sensors, started at
rest at ``y_d(0)`` with the static pressures (``start="rest"``), fixed RK4 sub-steps of 20 us
(``integrator="rk4"``), 1 ms control period. :data:`HOLD` holds ``y_d = 0``;
:func:`constant_load` and :func:`load_pulse` are the load variants of the studies.

Examples
--------
>>> eha_case(2.0)["episode_length"], eha_case(0.3, reference=HOLD)["reference"]["amplitude"]
(2.0, 0.0)
"""

from __future__ import annotations

from typing import Any

__all__ = ["ARM_ENV_ID", "EHA_ENV_ID", "HOLD", "PAPER_LOAD", "constant_load", "eha_case", "load_pulse"]

EHA_ENV_ID = "ehagym/EHA-v0"
ARM_ENV_ID = "ehagym/HydraulicArm-v0"
#: The reference ``y_d = 0`` (a sine of zero amplitude: every derivative zero).
HOLD: dict[str, Any] = {"type": "sine", "amplitude": 0.0}
#: The paper's single-EHA load ``300 + 100 sin(2 pi t)`` N.
PAPER_LOAD: dict[str, Any] = {"type": "sine", "offset": 300.0, "amplitude": 100.0, "frequency": 1.0}


def constant_load(force: float) -> dict[str, Any]:
    """A constant load ``F_L = force`` [N]."""
    return {"type": "constant", "value": float(force)}


def load_pulse(extra: float, start: float, end: float) -> dict[str, Any]:
    """The paper's load plus ``extra`` [N] over ``start <= t < end`` [s] (hard steps)."""
    return {"type": "sum", "terms": [
        PAPER_LOAD,
        {"type": "step", "time": float(start), "before": 0.0, "after": float(extra), "rise_time": 0.0},
        {"type": "step", "time": float(end), "before": 0.0, "after": -float(extra), "rise_time": 0.0},
    ]}


def eha_case(episode_length: float, **overrides: Any) -> dict[str, Any]:
    """Keyword arguments of ``ehagym/EHA-v0`` for the single-EHA study scenario (see the module docstring).

    Parameters
    ----------
    episode_length : float
        Episode length [s].
    **overrides
        Further env arguments (``params``, ``reference``, ``load``, ...).
    """
    return {"start": "rest", "integrator": "rk4", "substep": 2e-5, "sensors": "ideal",
            "episode_length": float(episode_length), **overrides}
