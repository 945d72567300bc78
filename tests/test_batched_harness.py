"""The batched episode loop: the batch size, the worker count and the backend change no number."""

from __future__ import annotations

import numpy as np
import pytest
from _extras import require_extra

from ehagym.evaluation import batches as B
from ehagym.evaluation import episode as E
from ehagym.evaluation import executors
from ehagym.evaluation.controllers import ControllerEntry
from ehagym.evaluation.runner import evaluate

ARM, EHA = "ehagym/HydraulicArm-v0", "ehagym/EHA-v0"
#: Arm seeds of ``paper_bounds``: 940001 infeasible, 940045 / 940064 cavitate within 20 ms under PI
#: (infeasible too), 940002 / 940003 ordinary.
ARM_SEEDS = (940001, 940002, 940003, 940045, 940064)
EHA_SEEDS = (3, 4, 5)


class RaiseAt:
    """Valve closed, then raises at step ``k`` (a third party's Python law that breaks)."""

    def __init__(self, n: int, k: int) -> None:
        self.n, self.k, self.i = n, k, 0

    def reset(self) -> None:
        self.i = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        self.i += 1
        if self.i > self.k:
            raise RuntimeError("boom")
        return np.full(self.n, 0.05, dtype=np.float32), state


class NanAt(RaiseAt):
    """Returns NaN at step ``k``."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        self.i += 1
        return np.full(self.n, np.nan if self.i > self.k else -0.05, dtype=np.float32), state


def _tasks(env_id: str, sensors: str, seeds: tuple[int, ...], length: float = 0.6) -> list[E.EpisodeTask]:
    n = 2 if env_id == ARM else 1
    draws = [{"randomize": "paper_bounds"}, {"randomize": False}] if env_id == ARM else [{"randomize": True}]
    entries = [ControllerEntry("pi", "spec", "pi"), ControllerEntry("blf_dsc", "spec", "blf_dsc"),
               ControllerEntry("qlf_dob", "spec", "qlf_dob"),
               ControllerEntry("pi_fast", "spec", "pi", {"k_p": 400.0, "k_i": 40.0}),
               ControllerEntry("raise", "object", RaiseAt(n, 150)),
               ControllerEntry("nan", "object", NanAt(n, 90))]
    out = []
    for draw in draws:
        for e in entries:
            for s in seeds:
                kw = {**draw, "sensors": sensors, "episode_length": length}
                out.append(E.EpisodeTask(env_id, kw, e, s, 0.1, None, record=(s == seeds[0]),
                                         max_steps=400 if e.label == "qlf_dob" else 10_000_000))
    return out


def _same(a: E.EpisodeOutcome, b: E.EpisodeOutcome) -> None:
    da, db = a.result.to_dict(), b.result.to_dict()
    da.pop("wall_time_s")
    db.pop("wall_time_s")
    assert da == db
    assert (a.trace is None) == (b.trace is None)
    if a.trace is not None:
        for f in ("e", "x3bar", "u", "z1", "x3bar_upper", "x3bar_lower", "feasibility_margin", "y", "y_d",
                  "cavitation"):
            x, y = getattr(a.trace, f), getattr(b.trace, f)
            assert (x is None) == (y is None) and (x is None or np.array_equal(x, y)), f
        assert set(a.log) == set(b.log)
        for k in a.log:
            assert np.array_equal(a.log[k], b.log[k]), k


def _run(tasks: list[E.EpisodeTask], max_envs: int | None) -> list[E.EpisodeOutcome]:
    batches = E.make_batches(tasks, 1, max_envs)
    assert sorted(id(t) for b in batches for t in b) == sorted(id(t) for t in tasks)
    got = {id(t): o for b in batches for t, o in zip(b, E.run_batch(b), strict=True)}
    return [got[id(t)] for t in tasks]


@pytest.mark.parametrize("sensors", ["ideal", "encoder8bit", "bench"])
@pytest.mark.parametrize("env_id", [ARM, EHA])
def test_batch_size_changes_no_number(env_id, sensors):
    tasks = _tasks(env_id, sensors, ARM_SEEDS if env_id == ARM else EHA_SEEDS)
    alone = [E.run_episode(t) for t in tasks]
    status = {o.result.status for o in alone}
    reasons = " ".join(str(o.result.reason) for o in alone)
    assert status == {"ok", "failed"}  # both kinds are in the comparison
    assert "controller raised" in reasons and "non-finite action" in reasons
    if env_id == ARM:
        assert "cavitation" in reasons and any(not o.result.feasible for o in alone)
    for max_envs in (None, 7):
        for a, b in zip(alone, _run(tasks, max_envs), strict=True):
            _same(a, b)


def test_batches_group_seeds_and_scenarios():
    tasks = _tasks(ARM, "ideal", ARM_SEEDS)
    tasks += [E.EpisodeTask(ARM, {"randomize": False, "sensors": "bench", "episode_length": 0.6},
                            ControllerEntry("pi", "spec", "pi"), 7, 0.1, None)]
    batches = E.make_batches(tasks, 2)
    keys = [{E.batch_key(t) for t in b} for b in batches]
    assert all(len(k) == 1 for k in keys)  # one scenario per batch (draw settings may differ)
    assert len(batches) == 2  # one per worker
    assert len(E.make_batches(tasks, 4)) == 3  # the big scenario split in two, the single one alone
    by_seed = E.make_batches(tasks[:-1], 5)  # cut in seed order: a seed's controllers replay one draw
    pairs = zip(by_seed, by_seed[1:], strict=False)
    assert all(max(t.seed for t in a) <= min(t.seed for t in b) for a, b in pairs)
    with pytest.raises(ValueError, match="one scenario"):
        E.run_batch([tasks[0], tasks[-1]])
    with pytest.raises(ValueError, match="n_workers"):
        E.make_batches(tasks, 0)


def test_memory_cap_bounds_the_batch(monkeypatch):
    monkeypatch.setattr(B, "MAX_BATCH_BYTES", 8 * len(B.PLANES) * 2 * 600 * 4)  # four arm episodes of 0.6 s
    batches = E.make_batches(_tasks(ARM, "ideal", ARM_SEEDS), 1)
    assert max(len(b) for b in batches) == 4


@pytest.mark.parametrize("env_id", [ARM, EHA])
def test_workers_and_ray_change_no_number(env_id):
    kw = {"randomize": "paper_bounds" if env_id == ARM else True, "episode_length": 0.5, "sensors": "bench"}
    seeds = ARM_SEEDS[:4] if env_id == ARM else EHA_SEEDS
    ctrls = ["pi", "blf_dsc"]
    one = evaluate(ctrls, env_id, seeds, env_kwargs=kw, transient=0.1, workers=1)
    starts = executors.pool_starts()
    two = evaluate(ctrls, env_id, seeds, env_kwargs=kw, transient=0.1, workers=2)
    assert executors.pool_starts() == starts + 1
    small = evaluate(ctrls, env_id, seeds, env_kwargs=kw, transient=0.1, workers=1, max_batch=1)
    runs = [two, small]
    if env_id == ARM:
        require_extra("ray")
        import ray

        try:
            runs.append(evaluate(ctrls, env_id, seeds, env_kwargs=kw, transient=0.1, backend="ray",
                                 ray_init_kwargs={"num_cpus": 2}))
        finally:
            ray.shutdown()
    for r in runs:
        assert [e.to_dict() | {"wall_time_s": 0} for e in r.episodes] == \
            [e.to_dict() | {"wall_time_s": 0} for e in one.episodes]
        assert r.summaries.keys() == one.summaries.keys()


def test_one_pool_per_study(tmp_path):
    from ehagym.evaluation.tuning.cli import run_study
    from ehagym.evaluation.tuning.objective import TuneSettings
    from ehagym.evaluation.tuning.study import study_trials

    settings = TuneSettings(episode_length=0.3, transient=0.1, n_random=1, corners=False,
                            rescore_plants=2, rescore_length=0.3, top_k=2, n_startup=4, batch=4)
    starts = executors.pool_starts()
    rec = run_study("pi", "ideal", 20, 0, tmp_path, workers=2, settings=settings, progress=False)
    assert executors.pool_starts() == starts + 1
    assert len(study_trials(tmp_path, "pi", "ideal")) == 20
    assert rec["n_trials"] == 20


def test_finished_episodes_cost_no_physics():
    tasks = _tasks(ARM, "ideal", (940002, 940045))  # 940045 cavitates within 20 ms under PI
    tasks = [t for t in tasks if t.entry.label == "pi" and t.env_kwargs["randomize"] == "paper_bounds"]
    sizes = []
    venv_cls = type(B._Cache.vector_env(tasks[0], 2).unwrapped)
    orig = venv_cls.step_arrays

    def spy(self, actions, envs):  # noqa: ANN001, ANN202
        sizes.append(len(envs))
        return orig(self, actions, envs)

    venv_cls.step_arrays = spy
    try:
        out = E.run_batch(tasks)
    finally:
        venv_cls.step_arrays = orig
    n_fail = out[1].result.n_steps
    assert out[1].result.status == "failed" and n_fail < 25
    assert sizes[:n_fail] == [2] * n_fail and set(sizes[n_fail:]) == {1}
    assert len(sizes) == out[0].result.n_steps
