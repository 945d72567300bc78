"""One run at a time per output folder: the OS lock, its holder's name, release when the holder dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _folder import digest

from ehagym.cli import main
from ehagym.evaluation.lock import LOCK_HOLDER, FolderBusyError, folder_lock

ROOT = Path(__file__).resolve().parents[1]
HOLD = """
import sys, time
from ehagym.evaluation.lock import folder_lock
with folder_lock(sys.argv[1], "holder test"):
    print("held", flush=True)
    time.sleep(120)
"""


@pytest.fixture
def held(tmp_path):
    """A folder whose lock another process holds (killed with SIGKILL at the end)."""
    folder = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert proc.stdout.readline().strip() == "held"
        yield folder, proc
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


def test_a_busy_folder_is_refused_naming_the_holder_and_freed_when_it_dies(held):
    folder, proc = held
    with pytest.raises(FolderBusyError, match=rf"in use by pid {proc.pid} .*holder test"):
        with folder_lock(folder, "second"):
            pass
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with folder_lock(folder, "after the holder died"):  # the OS released the dead holder's lock
        assert (folder / LOCK_HOLDER).is_file()
    assert not (folder / LOCK_HOLDER).exists()


@pytest.mark.parametrize("command", [
    ["evaluate", "--env", "ehagym/EHA-v0", "--controllers", "pi", "--episodes", "1", "--workers", "1",
     "--no-plots", "--no-progress", "--set", "env.episode_length=0.1", "--transient", "0.02"],
    ["tune", "--controller", "pi", "--setting", "ideal", "--trials", "1", "--no-progress"],
])
def test_cli_refuses_a_busy_out_folder_and_leaves_it_alone(held, capsys, command):
    folder, proc = held
    (folder / "summary.json").write_text("{}", encoding="utf-8")
    before = digest(folder)
    assert main([*command, "--out", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"in use by pid {proc.pid}" in err and err.count("\n") == 1
    assert digest(folder) == before


def test_lock_is_reentrant_in_one_process_and_a_refused_new_folder_is_removed(tmp_path):
    with folder_lock(tmp_path / "a", "outer"), folder_lock(tmp_path / "a", "inner"):
        assert (tmp_path / "a" / LOCK_HOLDER).is_file()
    # a run that wrote nothing into the folder it created leaves no folder behind
    with pytest.raises(ValueError, match="bad input"), folder_lock(tmp_path / "new" / "deeper", "run"):
        raise ValueError("bad input")
    assert not (tmp_path / "new" / "deeper").exists()
    (tmp_path / "file").write_text("x", encoding="utf-8")
    with pytest.raises(ValueError, match="is a file"), folder_lock(tmp_path / "file", "run"):
        pass
