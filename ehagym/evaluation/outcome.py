"""What one episode is and what it gives: the task a worker runs and the result it sends back.

:class:`EpisodeTask` (picklable: a batch is a list of them), :class:`EpisodeResult` (the metrics,
or why the episode failed; JSON round trip bit for bit) and :class:`EpisodeOutcome` (the result
with the recorded trace and the controller's log when asked for). The episode loop
(:mod:`ehagym.evaluation.episode`) makes them; the runner, the episode files and the studies read
them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ehagym.evaluation.controllers import ControllerEntry
from ehagym.evaluation.failures import FailureAnalysis
from ehagym.evaluation.metrics import ActuatorMetrics, EpisodeTrace

__all__ = ["EpisodeOutcome", "EpisodeResult", "EpisodeTask"]

@dataclass(frozen=True)
class EpisodeResult:
    """Outcome of one controller on one seed.

    Attributes
    ----------
    controller : str
        Controller label.
    seed : int
        Episode seed.
    status : {"ok", "failed"}
        ``failed``: the controller raised, returned a non-finite action, the plant state became
        non-finite, or the env terminated the episode (end stop, cavitation); ``reason`` says
        which. Failed episodes are never aggregated.
    reason : str or None
        Why it failed.
    n_steps : int
        Control steps run.
    terminated : bool
        The env terminated the episode early (a physical limit), rather than truncating it.
    termination_reason : str or None
        The env's ``info["termination_reason"]`` when terminated (``"end_stop"``, ...).
    feasibility_margin : float or None
        The episode's feasibility margin (min over the episode; ``None`` if not reported).
    feasible : bool
        ``feasibility_margin`` is absent or ``>= 0``.
    actuators : tuple of ActuatorMetrics
        Metrics per actuator (empty if failed, except for a terminated episode whose window
        held samples: then the metrics of the part that ran).
    wall_time_s : float
        Wall-clock time of the episode (not part of equality).
    failure : FailureAnalysis or None
        For a failed episode: when, on which actuator, why, and what saturated first before it
        (:mod:`ehagym.evaluation.failures`); ``None`` for a successful one (and in result files
        written before the harness analysed failures).
    controller_counts : dict of str to int
        Events the controller counted in the episode (its ``counts()``, when it has one: e.g. a
        residual policy's non-finite outputs replaced by the base command); empty otherwise.
    """

    controller: str
    seed: int
    status: Literal["ok", "failed"]
    reason: str | None
    n_steps: int
    terminated: bool
    feasibility_margin: float | None
    feasible: bool
    actuators: tuple[ActuatorMetrics, ...] = ()
    termination_reason: str | None = None
    wall_time_s: float = field(default=0.0, compare=False)
    failure: FailureAnalysis | None = None
    controller_counts: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (floats round-trip exactly)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["actuators"] = [_json_floats(a.as_dict()) for a in self.actuators]
        d["feasibility_margin"] = _json_float(self.feasibility_margin)
        d["failure"] = None if self.failure is None else self.failure.as_dict()
        d["controller_counts"] = dict(self.controller_counts)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EpisodeResult:
        """Inverse of :meth:`to_dict`; also reads files without the newer keys (they take defaults)."""
        known = {f.name for f in dataclasses.fields(ActuatorMetrics)}
        acts = tuple(
            ActuatorMetrics(**{k: (math.nan if v is None else float(v)) for k, v in a.items() if k in known})
            for a in d["actuators"]
        )
        fa = d.get("failure")
        return cls(
            controller=d["controller"],
            seed=int(d["seed"]),
            status=d["status"],
            reason=d["reason"],
            n_steps=int(d["n_steps"]),
            terminated=bool(d["terminated"]),
            feasibility_margin=d["feasibility_margin"],
            feasible=bool(d["feasible"]),
            actuators=acts,
            termination_reason=d.get("termination_reason"),
            wall_time_s=float(d.get("wall_time_s", 0.0)),
            failure=None if fa is None else FailureAnalysis.from_dict(fa),
            controller_counts={str(k): int(v) for k, v in (d.get("controller_counts") or {}).items()},
        )


@dataclass(frozen=True)
class EpisodeTask:
    """Everything a worker needs to run one (controller, seed) episode (picklable)."""

    env_id: str
    env_kwargs: dict[str, Any]
    entry: ControllerEntry
    seed: int
    transient: float
    t_end: float | None
    record: bool = False
    max_steps: int = 10_000_000


@dataclass
class EpisodeOutcome:
    """Result of :func:`ehagym.evaluation.episode.run_episode`, with the recorded signals when asked for."""

    result: EpisodeResult
    trace: EpisodeTrace | None = None
    log: dict[str, Any] | None = None


def _json_float(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _json_floats(d: Mapping[str, float]) -> dict[str, float | None]:
    return {k: _json_float(v) for k, v in d.items()}

