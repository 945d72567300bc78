"""The registry of used seed ranges, and the one check that two uses of seeds do not meet.

A seed picks one episode's plant draw, noise and load, so a seed that trained, tuned or selected
something reports a biased number when it is also an evaluation seed. Every use of seeds is
therefore named here or checked against what is named here:

* :data:`EVALUATION_SEEDS`: the seeds of every reported evaluation (benchmarks, randomized tables,
  fresh-seed checks, the protocol's final test) and the residual-RL validation seeds;
* :data:`TRAIN_SEED_BASE` and :data:`HELDOUT_SEED_BASE`: where the tuning plants start
  (:mod:`ehagym.evaluation.tuning.plants`);
* :data:`CALIBRATION_SEEDS`: the sensor seeds the ``bench_real`` preset is fitted on;
* the seeds of a residual-RL run: its own config (``train.train_seeds``, ``train.eval_seeds``).

:func:`check_disjoint` is the one disjointness check: every caller (tuning, the protocol's plant
sets, a training config, ``ehagym train``, the residual benchmarks) names its seed groups and gets
an error naming both groups, their spans and the shared seeds. :func:`check_unregistered` applies it
to every entry of the registry.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping

__all__ = [
    "CALIBRATION_SEEDS",
    "EVALUATION_SEEDS",
    "HELDOUT_SEED_BASE",
    "RL_VALIDATION",
    "TRAIN_SEED_BASE",
    "check_disjoint",
    "check_unregistered",
]

#: Seeds of the evaluations the harness reports (benchmarks, randomized tables, fresh-seed checks)
#: and of the residual-RL validation. Tuning and training seeds stay out of them:
#: :func:`check_unregistered`.
EVALUATION_SEEDS: dict[str, range] = {
    "evaluate": range(0, 100),
    "randomized_benchmark": range(1000, 1100),
    "fresh_seeds": range(5000, 5200),
    "judging_round": range(6000, 6200),
    "tuned_judging": range(7000, 7200),
    "rl_paired_bench": range(8000, 8100),
    "bench_real_rows": range(9000, 9008),
    "bench_real_effects": range(9100, 9200),
    "rl_validation": range(50_000, 50_100),
    "protocol_final": range(3_000_000, 3_010_000),
}
#: The registry entry of the residual-RL validation seeds: ``ehagym train``'s EvalCallback and the
#: choice of the committed models use them; no training, tuning or other evaluation does.
RL_VALIDATION = "rl_validation"
#: First seed of the tuning training plants (nominal and corners take the first four).
TRAIN_SEED_BASE = 100_000
#: First seed of the tuning held-out re-score plants.
HELDOUT_SEED_BASE = 200_000
#: Sensor seeds of the ``bench_real`` calibration (:mod:`ehagym.evaluation.calibration`): the fit
#: on the PI row; its reported rows run on ``EVALUATION_SEEDS["bench_real_rows"]``.
CALIBRATION_SEEDS = range(400_000, 400_004)

#: A group of seeds: a range (checked without listing it) or any collection of ints.
Seeds = range | Collection[int]


def _span(group: range | frozenset[int]) -> str:
    """``"lo-hi"`` of a group (with the count where it has gaps)."""
    if not len(group):
        return "none"
    lo, hi = min(group), max(group)
    if lo == hi:
        return str(lo)
    if len(group) == hi - lo + 1:
        return f"{lo}-{hi}"
    return f"{len(group)} seeds in {lo}-{hi}"


def _shared(a: range | frozenset[int], b: range | frozenset[int]) -> tuple[int, list[int]]:
    """Number of seeds ``a`` and ``b`` share, and the first five of them."""
    if isinstance(a, range) and isinstance(b, range) and a.step == b.step == 1:
        lo, hi = max(a.start, b.start), min(a.stop, b.stop)
        return max(hi - lo, 0), list(range(lo, min(hi, lo + 5)))
    small, big = (a, b) if len(a) <= len(b) else (b, a)
    common = sorted(s for s in small if s in big)
    return len(common), common[:5]


def _as_group(seeds: Seeds | Iterable[int]) -> range | frozenset[int]:
    return seeds if isinstance(seeds, range) else frozenset(int(s) for s in seeds)


def check_disjoint(**groups: Seeds) -> None:
    """Raise :class:`ValueError` if any two named seed groups share a seed.

    Parameters
    ----------
    **groups : range or collection of int
        ``{name: seeds}``; the names appear in the error (``**{"training seeds": ...}`` for names
        with spaces).

    Raises
    ------
    ValueError
        Naming both groups, their spans, how many seeds they share and the first shared ones.

    Examples
    --------
    >>> check_disjoint(train=range(10_000, 20_000), eval=[0, 1, 2])
    >>> check_disjoint(train=range(0, 10), eval=[5])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: seed sets train and eval overlap (1 shared seed(s), e.g. [5]; train: 0-9, eval: 5); the ...
    """
    sets = {name: _as_group(g) for name, g in groups.items()}
    names = list(sets)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            n, shared = _shared(sets[a], sets[b])
            if n:
                raise ValueError(
                    f"seed sets {a} and {b} overlap ({n} shared seed(s), e.g. {shared}; {a}: "
                    f"{_span(sets[a])}, {b}: {_span(sets[b])}); the seeds of different uses must be "
                    "disjoint (the registry: ehagym.evaluation.seeds)"
                )


def check_unregistered(allow: Collection[str] = (), registry: Mapping[str, Seeds] | None = None,
                       **groups: Seeds) -> None:
    """Raise :class:`ValueError` if a seed group meets an entry of the evaluation-seed registry.

    Parameters
    ----------
    allow : collection of str
        Registry entries the groups may meet (validation seeds: :data:`RL_VALIDATION`).
    registry : mapping, optional
        ``{name: seeds}`` of the evaluations (default :data:`EVALUATION_SEEDS`).
    **groups : range or collection of int
        ``{name: seeds}`` of the uses checked (``**{"tuning seeds": ...}``).

    Raises
    ------
    ValueError
        From :func:`check_disjoint`, naming the group and the entry (``evaluation seeds 'NAME'``).

    Examples
    --------
    >>> check_unregistered(**{"tuning seeds": range(100_000, 100_045)})
    >>> check_unregistered(**{"tuning seeds": [1042]})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: seed sets tuning seeds and evaluation seeds 'randomized_benchmark' overlap ...
    """
    registry = EVALUATION_SEEDS if registry is None else registry
    for name, seeds in registry.items():
        if name in allow:
            continue
        for what, group in groups.items():
            check_disjoint(**{what: group, f"evaluation seeds {name!r}": seeds})
