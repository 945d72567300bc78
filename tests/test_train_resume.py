"""``ehagym train --resume``: a killed run continued, its records appended, best kept, bad files refused."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _extras import require_extra
from _folder import digest

require_extra("rl")

from test_residual import tiny_config  # noqa: E402

# evaluations every 100 decisions, checkpoints every 200: a run killed at 300 has evaluated once
# after its last checkpoint
GRID = {"train__eval_freq": 100, "train__checkpoint_freq": 200}

KILL_AT = """
import json, os, signal, sys
from stable_baselines3.common.callbacks import BaseCallback
import agents.residual.train as T
from agents.residual.config import from_dict

class Kill(BaseCallback):
    def _on_step(self):
        if self.num_timesteps >= int(sys.argv[2]):
            os.kill(os.getpid(), signal.SIGKILL)
        return True

callbacks = T._callbacks
T._callbacks = lambda *a: callbacks(*a) + [Kill()]
T.train(from_dict(json.loads(sys.argv[1])))
"""


def monitor_rows(out: Path) -> list[dict[str, str]]:
    lines = (out / "monitor" / "train.monitor.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("#")
    return list(csv.DictReader(lines[1:]))


def evaluations(out: Path) -> tuple[np.ndarray, np.ndarray]:
    with np.load(out / "eval" / "evaluations.npz") as d:
        return d["timesteps"], d["results"]


def test_killed_run_resumed_continues_the_uninterrupted_record(tmp_path):
    from agents.residual.train import train

    whole = train(tiny_config(tmp_path, train__total_timesteps=400, train__out=str(tmp_path / "a"), **GRID))
    a = Path(whole["out"])

    cfg = tiny_config(tmp_path, train__total_timesteps=400, train__out=str(tmp_path / "b"), **GRID)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1]),
                                                        os.environ.get("PYTHONPATH", "")])}
    killed = subprocess.run([sys.executable, "-c", KILL_AT, json.dumps(cfg.to_dict()), "300"],
                            env=env, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -9, killed.stderr
    b = tmp_path / "b"
    assert not (b / "model.zip").exists()
    ts, res = evaluations(b)
    assert ts.tolist() == [100, 200, 300]
    stored_best = float(res.mean(axis=1).max())
    best_before = (b / "best" / "best_model.zip").read_bytes()

    ckpt = b / "checkpoints" / "rl_model_200_steps.zip"
    info = train(cfg, resume=ckpt)

    # the same steps and the same evaluation grid as the uninterrupted run
    assert info["num_timesteps"] == whole["num_timesteps"] == 400
    ts_a, res_a = evaluations(a)
    ts_b, res_b = evaluations(b)
    assert ts_b.tolist() == ts_a.tolist() == [100, 200, 300, 400]
    assert np.array_equal(res_b[:2], res_a[:2])  # the record up to the checkpoint is kept as it was
    assert sorted(p.name for p in (b / "checkpoints").glob("rl_model_*_steps.zip")) == \
        sorted(p.name for p in (a / "checkpoints").glob("rl_model_*_steps.zip"))

    # one contiguous monitor: the killed run's rows up to the checkpoint, then the resumed run's
    rows_a, rows_b = monitor_rows(a), monitor_rows(b)
    dec = [int(r["decisions"]) for r in rows_b]
    assert dec == sorted(dec) and dec[-1] <= 400
    assert [float(r["t"]) for r in rows_b] == sorted(float(r["t"]) for r in rows_b)
    keys = ("r", "l", "mean_abs_error_mm", "decisions")
    before = [[r[k] for k in keys] for r in rows_b if int(r["decisions"]) <= 200]
    assert before == [[r[k] for k in keys] for r in rows_a if int(r["decisions"]) <= 200]
    assert any(int(r["decisions"]) > 200 for r in rows_b)

    # best/: the better of the stored best and what the resumed run found
    new_best = float(res_b[2:].mean(axis=1).max())
    replaced = new_best > stored_best
    assert ((b / "best" / "best_model.zip").read_bytes() == best_before) is not replaced
    assert info["best"] == {"mean_return": pytest.approx(max(stored_best, new_best)),
                            "replaced_this_run": replaced}

    # this run's and the whole run's decisions and times apart
    saved = json.loads((b / "train_info.json").read_text(encoding="utf-8"))
    this, run = saved["this_run"], saved["whole_run"]
    assert this["start_timesteps"] == 200 and this["decisions"] == 200 and run["decisions"] == 400
    assert this["dropped_after_checkpoint"]["evaluations"] == 1
    assert this["dropped_after_checkpoint"]["monitor_rows"] >= 1
    assert run["wall_time_s"] > this["wall_time_s"] > 0
    assert this["decisions_per_s"] == pytest.approx(200 / this["wall_time_s"])
    assert saved["wall_time_s"] == run["wall_time_s"] and saved["num_timesteps"] == 400


def test_resume_keeps_best_unless_beaten(tmp_path):
    from agents.residual.train import train

    cfg = tiny_config(tmp_path, train__total_timesteps=200)
    out = Path(train(cfg)["out"])
    best = out / "best" / "best_model.zip"
    ev = out / "eval" / "evaluations.npz"

    def stored(value: float) -> bytes:
        with np.load(ev) as d:
            np.savez(ev, timesteps=d["timesteps"], results=np.full_like(d["results"], value),
                     ep_lengths=d["ep_lengths"])
        return best.read_bytes()

    old = stored(1e9)  # nothing the resumed run finds beats this
    info = train(tiny_config(tmp_path, train__total_timesteps=300), resume=out / "model.zip",
                 allow_missing_stats=True)  # a final model has no replay buffer beside it
    assert best.read_bytes() == old and info["best"] == {"mean_return": 1e9, "replaced_this_run": False}
    assert evaluations(out)[0].tolist() == [100, 200, 300]

    old = stored(-1e9)  # anything beats this
    ckpt = out / "checkpoints" / "rl_model_300_steps.zip"
    info = train(tiny_config(tmp_path, train__total_timesteps=400), resume=ckpt)
    assert best.read_bytes() != old and info["best"]["replaced_this_run"]
    assert info["best"]["mean_return"] == pytest.approx(evaluations(out)[1][3].mean())
    assert evaluations(out)[0].tolist() == [100, 200, 300, 400]


def test_bad_resume_files_are_refused_before_anything_is_written(tmp_path, capsys):
    from agents.residual.train import train
    from ehagym.cli import main

    cfg = tiny_config(tmp_path, train__total_timesteps=200)
    out = Path(train(cfg)["out"])
    ck = out / "checkpoints"
    ckpt = ck / "rl_model_200_steps.zip"
    vn = ck / "rl_model_vecnormalize_200_steps.pkl"
    rb = ck / "rl_model_replay_buffer_200_steps.pkl"
    ev = out / "eval" / "evaluations.npz"

    def refused(args: list[str], *names: str) -> str:
        before = digest(out)
        assert main(["train", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
        for name in names:
            assert name in err, (name, err)
        assert digest(out) == before
        return err

    resume = ["--resume", str(ckpt), "--set", "train.total_timesteps=300"]
    refused(["--resume", str(tmp_path / "nonexistent.zip")], "nonexistent.zip", "does not exist")
    for path, damage in ((ckpt, "truncate"), (vn, "garbage"), (rb, "garbage"), (ev, "garbage"),
                         (vn, "remove"), (rb, "remove")):
        kept = path.read_bytes()
        if damage == "truncate":
            path.write_bytes(kept[: len(kept) // 2])
        elif damage == "garbage":
            path.write_bytes(b"not a pickle, not a zip")
        else:
            path.unlink()
        err = refused(resume, str(path))
        if damage == "remove":
            assert "--allow-missing-stats" in err
        path.write_bytes(kept)
    # a fresh run into a folder that holds a run is refused, and replaces it with --overwrite
    config = ["--config", str(out / "config.yaml"), "--set", "train.total_timesteps=100"]
    refused(config, str(out), "--overwrite")
    assert main(["train", *config, "--overwrite"]) == 0
    assert not ckpt.exists() and evaluations(out)[0].tolist() == [100]
    assert json.loads((out / "train_info.json").read_text(encoding="utf-8"))["num_timesteps"] == 100
