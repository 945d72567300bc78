"""``residual:`` and ``sb3:`` controllers on harness batches: the batch size changes no number."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from _extras import require_extra

import ehagym  # noqa: F401
from ehagym.evaluation.runner import evaluate

require_extra("rl")

ARM = "ehagym/HydraulicArm-v0"
KW = {"randomize": True, "episode_length": 0.6}
SEEDS = [0, 1, 2, 3]
MODELS = Path(__file__).resolve().parents[1] / "models"
#: a residual on an analytic base, and one without a base (pure RL)
RESIDUALS = [f"residual:{MODELS / 'residual_blf_dsc_sac'}", f"residual:{MODELS / 'pure_sac'}"]


@pytest.fixture(scope="module")
def sb3_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An SB3 model on the arm's own observation (untrained: its actions are small but not zero)."""
    import stable_baselines3 as sb3

    model = sb3.PPO("MlpPolicy", gym.make(ARM, **KW), n_steps=16, batch_size=16,
                    policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
    path = tmp_path_factory.mktemp("sb3") / "ppo_arm.zip"
    model.save(path)
    return path


def _same_traces(a: tuple, b: tuple) -> None:
    (ta, la), (tb, lb) = a, b
    for f in dataclasses.fields(ta):
        x, y = getattr(ta, f.name), getattr(tb, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x is not None and y is not None and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name
    assert set(la) == set(lb)
    for k in la:
        assert np.array_equal(la[k], lb[k]), k


def test_batch_size_changes_no_number(sb3_zip, monkeypatch):
    from agents.residual.controller import ResidualController
    from agents.residual.sb3 import SB3Controller

    rows: dict[str, list[int]] = {"residual": [], "sb3": []}
    for key, cls in (("residual", ResidualController), ("sb3", SB3Controller)):
        def counted(self, observation, envs, episode_start=None, _f=cls.predict_rows, _key=key):  # noqa: ANN001, ANN202
            rows[_key].append(len(envs))
            return _f(self, observation, envs, episode_start)

        monkeypatch.setattr(cls, "predict_rows", counted)
    specs = {"pi": "pi", **{s: s for s in RESIDUALS}, "sb3": f"sb3:{sb3_zip}"}
    runs = {}
    for max_batch in (1, None):
        for v in rows.values():
            v.clear()
        runs[max_batch] = evaluate(specs, ARM, SEEDS, env_kwargs=KW, transient=0.1, workers=1,
                                   max_batch=max_batch, record=True)
        # the harness drives these controllers through predict_rows: one row per call alone,
        # every seed of a controller in one call when the batch holds them all
        assert max(rows["residual"]) == (1 if max_batch == 1 else len(SEEDS))
        assert max(rows["sb3"]) == (1 if max_batch == 1 else len(SEEDS))
    alone, batched = runs[1], runs[None]
    assert len(alone.episodes) == len(batched.episodes) == len(specs) * len(SEEDS)
    for a, b in zip(alone.episodes, batched.episodes, strict=True):
        da, db = a.to_dict(), b.to_dict()
        da.pop("wall_time_s")
        db.pop("wall_time_s")
        assert da == db, (a.controller, a.seed)
        assert a.controller_counts == b.controller_counts
        if a.controller in RESIDUALS:
            assert a.controller_counts == {"residual_nonfinite": 0}
    assert any(e.status == "ok" for e in alone.episodes if e.controller == RESIDUALS[0])
    assert set(alone.traces) == set(batched.traces) and len(alone.traces) == len(alone.episodes)
    for key in alone.traces:
        _same_traces(alone.traces[key], batched.traces[key])
    log = alone.traces[(RESIDUALS[0], SEEDS[0])][1]
    assert set(log) == {"u_base", "residual", "u_applied", "residual_nonfinite"}
    assert np.any(log["residual"] != 0)  # the policy does act


def test_rows_get_the_actions_of_single_controllers():
    """Rows 0, 1, 2 side by side, row 1 finishing early and starting over: each as its own controller."""
    from agents.residual.controller import load_residual_controller

    envs = [gym.make(ARM, **KW) for _ in range(3)]
    proto = load_residual_controller(MODELS / "residual_blf_dsc_sac", envs[0])
    batch = copy.deepcopy(proto)
    singles = [copy.deepcopy(proto) for _ in range(3)]
    obs = [env.reset(seed=s)[0] for env, s in zip(envs, (10, 11, 12), strict=True)]
    first = np.ones(3, bool)
    n_hold = proto.n_hold
    for k in range(8 * n_hold):
        # row 1 stops after 2.5 holds, is away a while, and runs a new episode from step 4 holds + 3
        live = [0, 2] if 25 <= k < 4 * n_hold + 3 else [0, 1, 2]
        if k == 4 * n_hold + 3:
            obs[1] = envs[1].reset(seed=13)[0]
            first[1] = True
            rows_1 = {key: v.copy() for key, v in batch.log(env=1).items()}
            single_1 = singles[1].log()
            assert all(np.array_equal(rows_1[key], single_1[key]) for key in single_1)
            assert len(rows_1["u_applied"]) == 25
        idx = np.array(live, dtype=np.int64)
        u = batch.predict_rows(np.stack([obs[i] for i in live]), idx, episode_start=first[idx])
        for r, i in enumerate(live):
            want, _ = singles[i].predict(obs[i], episode_start=np.array([first[i]]))
            assert np.array_equal(u[r], want), (k, i)
            obs[i] = envs[i].step(u[r])[0]
            first[i] = False
    for i in range(3):
        assert batch.counts(env=i) == singles[i].counts()
        mine, alone = batch.log(env=i), singles[i].log()
        assert set(mine) == set(alone)
        for key in alone:
            assert np.array_equal(mine[key], alone[key]), (i, key)
    assert len(batch.log(env=1)["u_applied"]) == 8 * n_hold - (4 * n_hold + 3)  # the new episode only
    assert batch.counts() == batch.counts(env=0) and batch.log().keys() == batch.log(env=0).keys()
    with pytest.raises(ValueError, match="does not fit"):
        batch.predict_rows(np.stack(obs)[:, :5], np.arange(3))


def test_sb3_rows_are_the_one_row_forward(sb3_zip):
    from agents.residual.sb3 import load_sb3_controller

    ctrl = load_sb3_controller(str(sb3_zip))
    x = np.random.default_rng(0).normal(size=(64, ctrl.model.observation_space.shape[0])).astype(np.float32)
    got = ctrl.predict_rows(x, np.arange(64))
    assert got.shape == (64, 2)
    for r in range(64):
        assert np.array_equal(got[r], ctrl.predict(x[r])[0])
