"""Controller evaluation: metrics, the parallel runner, the paper reproduction and plots.

Importing this package never imports torch or stable-baselines3 (SB3 models are loaded lazily,
only when one is evaluated).
"""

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
