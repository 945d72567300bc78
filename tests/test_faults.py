"""Fault injection: kill -9 at every phase of a run, failed and concurrent runs, orphans.

Runs the CLI in its own process group on the stand-in env (slowed by ``env.step_delay``) and the
arm; ``kill -9`` hits the command's main process only, so its workers must die with it.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ehagym.evaluation.runner import evaluate

TESTS_DIR = str(Path(__file__).resolve().parent)
TOY = "standin:ToyEHA-v0"
N = 10
#: Delays the commit of a finished run by 3 s, so that a kill can land during the final write.
SLOW_COMMIT = '''
import time
import ehagym.evaluation.runner as _r
_commit = _r.commit_run
def _slow(out):
    time.sleep(3.0)
    return _commit(out)
_r.commit_run = _slow
'''


def _env(tmp_path: Path, slow_commit: bool = False) -> dict[str, str]:
    env = dict(os.environ)
    paths = [TESTS_DIR, env.get("PYTHONPATH", "")]
    if slow_commit:
        hook = tmp_path / "hook"
        hook.mkdir(exist_ok=True)
        (hook / "sitecustomize.py").write_text(SLOW_COMMIT)
        paths.insert(0, str(hook))
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def _evaluate_cmd(out: Path, *extra: str, workers: int = 2) -> list[str]:
    return [sys.executable, "-m", "ehagym.cli", "evaluate", "--env", TOY, "--controllers", "pi",
            "--episodes", str(N), "--out", str(out), "--no-progress", "--workers", str(workers),
            "--set", "env.episode_length=0.3", "--set", "env.step_delay=0.003",
            "--set", "eval.transient=0.05", *extra]


def _spawn(cmd: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for(proc: subprocess.Popen, cond, timeout: float = 90.0) -> None:  # noqa: ANN001
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before it could be killed: {proc.communicate()}")
        time.sleep(0.01)
    pytest.fail("the run never reached the phase to kill it in")


def _kill9_and_check_no_orphans(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGKILL)  # the main process only: its workers must follow it
    proc.wait(timeout=10)
    _check_group_gone(proc)


def _live_members(pgid: int) -> list[str]:
    """``pid stat args`` of the group's processes that are not zombies (dead, awaiting their reaper)."""
    out = subprocess.run(["ps", "-e", "-o", "pid=,pgid=,stat=,args="], capture_output=True, text=True).stdout
    rows = [ln.split(None, 3) for ln in out.splitlines()]
    return [" ".join(r) for r in rows if len(r) >= 3 and r[1] == str(pgid) and not r[2].startswith("Z")]


def _check_group_gone(proc: subprocess.Popen) -> None:
    """No process of the command's group is alive 20 s after it ended (a zombie has already exited).

    A worker killed with its parent goes at once; one still starting (importing, on a loaded
    machine for seconds) exits at its initializer, which finds its parent gone.
    """
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        if not _live_members(proc.pid):
            return
        time.sleep(0.05)
    alive = subprocess.run(["ps", "-o", "pid,args", "-g", str(proc.pid)], capture_output=True,
                           text=True).stdout
    pytest.fail(f"processes of the command's group alive 20 s after kill -9:\n{alive}")


def _digest(folder: Path) -> dict[str, str]:
    """Every result file of ``folder`` by content (the staging folder and the lock are not results)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        ours = rel.parts[0].startswith(".staging") or rel.name.startswith(".ehagym.lock")
        if p.is_file() and not ours:
            out[str(rel)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _values(folder: Path) -> dict:
    data = json.loads((folder / "summary.json").read_text())
    for k in ("n_computed", "n_reused"):
        data.pop(k, None)
    for e in data["episodes"]:
        e.pop("wall_time_s", None)
    return data


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("reference") / "run"
    subprocess.run(_evaluate_cmd(out, "--no-plots", workers=1), env=_env(out.parent), check=True,
                   capture_output=True)
    return _values(out)


@pytest.mark.parametrize("phase", ["before the first output", "mid-compute", "during the final write"])
def test_kill_9_then_resume_equals_an_uninterrupted_run(tmp_path, reference, phase):
    out = tmp_path / "run"
    staged = out / ".staging" / "episodes" / "pi"
    proc = _spawn(_evaluate_cmd(out, "--no-plots"), _env(tmp_path, slow_commit=phase.startswith("during")))
    if phase == "before the first output":
        _wait_for(proc, lambda: (out / ".staging").exists())
        assert not staged.exists() or not list(staged.glob("seed_*.json"))
    elif phase == "mid-compute":
        _wait_for(proc, lambda: staged.exists() and len(list(staged.glob("seed_*.json"))) >= 2)
    else:
        _wait_for(proc, lambda: (out / ".staging" / "summary.json").exists())
    _kill9_and_check_no_orphans(proc)
    assert not (out / "summary.json").exists()  # nothing of the killed run replaced a result
    if phase != "before the first output":
        n_staged = len(list(staged.glob("seed_*.json")))
        assert n_staged >= 2 and (phase == "during the final write") == (n_staged == N)
    res = subprocess.run(_evaluate_cmd(out, "--no-plots", "--resume"), env=_env(tmp_path),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert _values(out) == reference
    assert not (out / ".staging").exists()


def test_failed_and_killed_runs_leave_the_previous_results_byte_identical(tmp_path):
    out = tmp_path / "run"
    subprocess.run(_evaluate_cmd(out, workers=1), env=_env(tmp_path), check=True, capture_output=True)
    before = _digest(out)
    assert "summary.json" in before and "boxplots.png" in before
    # killed mid-compute, without --resume, another config
    proc = _spawn(_evaluate_cmd(out, "--set", "pi.k_p=50"), _env(tmp_path))
    staged = out / ".staging" / "episodes" / "pi"
    _wait_for(proc, lambda: staged.exists() and len(list(staged.glob("seed_*.json"))) >= 2)
    _kill9_and_check_no_orphans(proc)
    assert _digest(out) == before

    # failed mid-run (an error after some episodes finished)
    class Boom(Exception):
        pass

    seen = []

    def boom(r):  # noqa: ANN001, ANN202
        seen.append(r)
        if len(seen) == 3:
            raise Boom

    with pytest.raises(Boom):
        evaluate(["pi"], TOY, range(N), env_kwargs={"episode_length": 0.3}, transient=0.05, workers=1,
                 out=out, controller_configs={"pi": {"k_p": 60.0}}, on_episode=boom)
    assert _digest(out) == before
    # a bad input is refused before anything is touched
    res = subprocess.run(_evaluate_cmd(out, "--workers", "0"), env=_env(tmp_path), capture_output=True,
                         text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert _digest(out) == before


def test_a_concurrent_run_is_refused_and_the_first_finishes_intact(tmp_path, reference):
    out = tmp_path / "run"
    first = _spawn(_evaluate_cmd(out, "--no-plots"), _env(tmp_path))
    _wait_for(first, lambda: (out / ".staging").exists())
    second = subprocess.run(_evaluate_cmd(out, "--no-plots"), env=_env(tmp_path), capture_output=True,
                            text=True, timeout=60)
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert str(first.pid) in second.stderr  # the holder is named
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert _values(out) == reference


def test_sigterm_stops_the_workers_and_keeps_what_finished(tmp_path):
    out = tmp_path / "run"
    proc = _spawn(_evaluate_cmd(out, "--no-plots"), _env(tmp_path))
    staged = out / ".staging" / "episodes" / "pi"
    _wait_for(proc, lambda: staged.exists() and len(list(staged.glob("seed_*.json"))) >= 2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert "--resume" in err and "Traceback" not in err
    assert len(list(staged.glob("seed_*.json"))) >= 2
    _check_group_gone(proc)


#: Delays the final write of a study (its winner and study.json) by 3 s.
SLOW_STUDY_WRITE = """
import time
import ehagym.evaluation.tuning.cli as _t
_write = _t._write_outputs
def _slow(*a, **k):
    time.sleep(3.0)
    return _write(*a, **k)
_t._write_outputs = _slow
"""
TUNE_SETS = ("tune.episode_length=0.6", "tune.transient=0.1", "tune.n_random=1", "tune.corners=false",
             "tune.rescore_plants=1", "tune.rescore_length=0.6", "tune.batch=2", "tune.n_startup=4")


def _tune_cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "ehagym.cli", "tune", "--controller", "pi", "--setting", "ideal",
            "--trials", "12", "--workers", "2", "--no-progress", "--out", str(out),
            *(f for s in TUNE_SETS for f in ("--set", s)), *extra]


@pytest.fixture(scope="module")
def full_study(tmp_path_factory) -> tuple[dict, dict]:
    from ehagym.evaluation.tuning.study import study_trials

    out = tmp_path_factory.mktemp("full_study") / "study"
    subprocess.run(_tune_cmd(out), env=_env(out.parent), check=True, capture_output=True, timeout=300)
    rec = json.loads((out / "pi.study.json").read_text())
    winner = {k: rec[k] for k in ("best_params", "best_value", "best_slot")}
    return study_trials(out, "pi", "ideal"), winner


@pytest.mark.parametrize("phase", ["before the first output", "mid-compute", "during the final write"])
def test_kill_9_of_a_study_with_workers_leaves_no_process_and_resumes_exactly(tmp_path, full_study, phase):
    from ehagym.evaluation.tuning.study import study_trials

    out = tmp_path / "study"
    if phase == "during the final write":
        hook = tmp_path / "hook"
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(SLOW_STUDY_WRITE)
        env = _env(tmp_path)
        env["PYTHONPATH"] = os.pathsep.join([str(hook), env["PYTHONPATH"]])
    else:
        env = _env(tmp_path)
    proc = _spawn(_tune_cmd(out), env)
    journal = out / "pi.journal"

    def n_trials() -> int:
        try:
            return len(study_trials(out, "pi", "ideal")) if journal.exists() else 0
        except (KeyError, ValueError, OSError):  # the study is being created
            return 0

    if phase == "before the first output":
        _wait_for(proc, lambda: out.exists())
    elif phase == "mid-compute":
        _wait_for(proc, lambda: n_trials() >= 2, timeout=120)
    else:
        _wait_for(proc, lambda: n_trials() == 12, timeout=120)
    _kill9_and_check_no_orphans(proc)
    assert not (out / "pi.study.json").exists()
    resume = ("--resume",) if journal.exists() else ()  # nothing written yet: the user starts it again
    subprocess.run(_tune_cmd(out, *resume), env=_env(tmp_path), check=True, capture_output=True, timeout=300)
    trials, winner = full_study
    assert study_trials(out, "pi", "ideal") == trials
    rec = json.loads((out / "pi.study.json").read_text())
    assert {k: rec[k] for k in winner} == winner
