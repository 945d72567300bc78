"""The registry of used seed ranges and its one disjointness check."""

from __future__ import annotations

import itertools

import pytest

from ehagym.evaluation.seeds import (
    EVALUATION_SEEDS,
    HELDOUT_SEED_BASE,
    RL_VALIDATION,
    TRAIN_SEED_BASE,
    check_disjoint,
    check_unregistered,
)


def test_the_registered_ranges_are_disjoint_and_below_the_tuning_seeds():
    check_disjoint(**EVALUATION_SEEDS)
    assert RL_VALIDATION in EVALUATION_SEEDS
    below = {k: r for k, r in EVALUATION_SEEDS.items() if r.stop <= TRAIN_SEED_BASE}
    assert set(EVALUATION_SEEDS) - set(below) == {"protocol_final"}  # above every tuning plant set
    check_unregistered(**{"tuning seeds": range(TRAIN_SEED_BASE, HELDOUT_SEED_BASE + 1000)})


def test_the_error_names_both_groups_their_spans_and_the_shared_seeds():
    with pytest.raises(ValueError) as err:
        check_disjoint(**{"training seeds": range(7990, 8010), "benchmark seeds": [8005, 9000, 8000]})
    msg = str(err.value)
    assert "seed sets training seeds and benchmark seeds overlap (2 shared seed(s), e.g. [8000, 8005]" in msg
    assert "training seeds: 7990-8009, benchmark seeds: 3 seeds in 8000-9000" in msg
    with pytest.raises(ValueError, match=r"validation seeds and evaluation seeds 'judging_round' overlap"
                                         r" \(1 shared seed\(s\), e.g. \[6000\]; validation seeds: 6000, "
                                         r"evaluation seeds 'judging_round': 6000-6199\)"):
        check_unregistered(**{"validation seeds": [6000]})


@pytest.mark.parametrize(("a", "b"), [(range(0, 100, 10), range(5, 100, 5)), (range(0, 10**6), [999_999]),
                                      (range(0, 100, 2), range(1, 100, 3)), ({3, 4}, (4,))])
def test_every_kind_of_group_is_compared_seed_by_seed(a, b):
    n = len(set(a) & set(b))
    assert n
    with pytest.raises(ValueError, match=rf"\({n} shared seed\(s\)"):
        check_disjoint(a=a, b=b)


def test_disjoint_groups_and_allowed_entries_pass():
    for a, b in itertools.combinations([range(0, 10), range(10, 20), [20, 30], range(31, 100, 7), ()], 2):
        check_disjoint(a=a, b=b)
    check_unregistered(allow=(RL_VALIDATION,), **{"validation seeds": range(50_000, 50_010)})
    with pytest.raises(ValueError, match="evaluation seeds 'rl_validation'"):
        check_unregistered(**{"training seeds": range(50_000, 50_010)})
    with pytest.raises(ValueError, match="evaluation seeds 'a_new_benchmark'"):
        check_unregistered(registry={"a_new_benchmark": range(100_000, 100_010)},
                           **{"tuning seeds": [100_003]})
