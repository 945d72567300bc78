"""Controller evaluation: metrics, the parallel runner, the paper reproduction and plots.

Importing this package never imports torch or stable-baselines3 (SB3 models are loaded lazily,
only when one is evaluated). Its names below are loaded on first use, so that a worker process or
the command line imports only the modules it needs (``ehagym.evaluation.executors`` alone starts a
pool before the harness is loaded).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from ehagym.evaluation.metrics import DEFAULT_TRANSIENT, METRICS, ActuatorMetrics
    from ehagym.evaluation.runner import EpisodeResult, EvaluationResult, evaluate
    from ehagym.evaluation.stats import ControllerSummary, MetricSummary

__all__ = [
    "DEFAULT_TRANSIENT",
    "METRICS",
    "ActuatorMetrics",
    "ControllerSummary",
    "EpisodeResult",
    "EvaluationResult",
    "MetricSummary",
    "evaluate",
]

#: Where each name of :data:`__all__` is defined.
_HOMES = {"DEFAULT_TRANSIENT": "metrics", "METRICS": "metrics", "ActuatorMetrics": "metrics",
          "MetricSummary": "stats", "ControllerSummary": "stats", "EpisodeResult": "runner",
          "EvaluationResult": "runner", "evaluate": "runner"}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
