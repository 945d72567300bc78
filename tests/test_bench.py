"""``ehagym bench``: entry-point rows, targets, the README section, the command (no timing asserts)."""

from __future__ import annotations

import ast
import json
from pathlib import Path
from types import SimpleNamespace

import pytest
from _extras import needs_extra

import ehagym
from ehagym import bench
from ehagym.cli import main as cli_main

PKG = Path(ehagym.__file__).parent


def test_ehagym_never_imports_agents() -> None:
    """ehagym reaches agents only through entry points (controllers, bench rows)."""
    offenders = []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.relative_to(PKG)}: {n}" for n in names if n.split(".")[0] == "agents"]
    assert not offenders, offenders


def _fake_entry_points(monkeypatch: pytest.MonkeyPatch, fns: dict) -> None:
    eps = [SimpleNamespace(name=name, load=(lambda f=fn: f)) for name, fn in fns.items()]

    def entry_points(group: str) -> list:
        assert group == bench.ENTRY_POINT_GROUP
        return eps

    monkeypatch.setattr(bench.metadata, "entry_points", entry_points)


def test_entry_point_rows_are_collected(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = {}

    def with_quick(quick: bool = False) -> list[dict]:
        seen["quick"] = quick
        return [{"name": "ctl alone", "steps_per_s": 1e5, "sim_s_per_wall_s": 100.0}]

    def plain() -> list[dict]:
        return [{"name": "ctl in the loop", "steps_per_s": 2e4}]

    def broken() -> list[dict]:
        raise RuntimeError("boom")

    def wrong() -> dict:
        return {"name": "not a list"}

    _fake_entry_points(monkeypatch,
                       {"b_plain": plain, "a_quick": with_quick, "c_broken": broken, "d_wrong": wrong})
    rows = bench.entry_point_rows(quick=True)
    assert seen == {"quick": True}
    assert [r["entry_point"] for r in rows] == ["a_quick", "b_plain", "c_broken", "d_wrong"]
    assert rows[0]["name"] == "ctl alone" and rows[0]["group"] == "entry point"
    assert "boom" in rows[2]["error"] and "not a list" in rows[3]["error"]
    text = bench.markdown({"meta": _META, "rows": rows, "done_when": {}})
    assert "ctl in the loop" in text and "RuntimeError: boom" in text


_META = {"date": "d", "machine": "m", "cpus": 2, "loadavg_start": [1.0], "loadavg_end": [1.0],
         "clock": "wall", "peer": "p", "quick": True}


def _rows(single: float, track: float, rand: float, kern: float, peer: float = 1000.0) -> list[dict]:
    arm = bench.IDS[0]
    rows = [
        {"group": "single", "name": "peer", "env": bench.PEER_ID, "steps_per_s": peer,
         "sim_s_per_wall_s": peer * 1e-4, "runs_steps_per_s": [peer], "ratio_to_peer": 1.0},
        {"group": "single", "name": arm, "env": arm, "steps_per_s": single, "sim_s_per_wall_s": single * 1e-3,
         "runs_steps_per_s": [single], "ratio_to_peer": single / peer},
        {"group": "kernel", "env": arm, "actions": "random", "n_envs": 256, "steps_per_s": kern,
         "sim_s_per_wall_s": kern * 1e-3, "vector_env_share_of_kernel_rate": rand / kern},
    ]
    for mode, rate in (("tracking", track), ("random", rand)):
        rows.append({"group": "vector", "env": arm, "n_envs": 256, "actions": mode, "threads": 2,
                     "steps_per_s": rate, "sim_s_per_wall_s": rate * 1e-3})
    return rows


def test_done_when_ratios_and_verdicts() -> None:
    d = bench.done_when(_rows(single=5000.0, track=20000.0, rand=900.0, kern=1000.0))
    assert d["single_arm_over_peer"] == {"value": 5.0, "target": 4.0, "held": True}
    assert d["vector256_tracking_2threads_over_peer"]["value"] == 20.0
    assert not d["vector256_tracking_2threads_over_peer"]["held"]
    assert d["vector256_random_2threads_over_kernel"]["value"] == pytest.approx(0.9)
    assert d["vector256_random_2threads_over_kernel"]["held"]
    d = bench.done_when(_rows(single=3000.0, track=40000.0, rand=800.0, kern=1000.0))
    assert not d["single_arm_over_peer"]["held"] and d["vector256_tracking_2threads_over_peer"]["held"]
    assert not d["vector256_random_2threads_over_kernel"]["held"]


def test_readme_section_is_replaced_in_place(tmp_path: Path) -> None:
    res = {"meta": _META, "rows": _rows(5000.0, 40000.0, 900.0, 1000.0), "done_when": {}}
    res["done_when"] = bench.done_when(res["rows"])
    readme = tmp_path / "README.md"
    readme.write_text("# Benchmarks\n\nkept above\n\n<!-- results:begin -->\nother\n<!-- results:end -->\n")
    bench.write_readme(readme, res)
    first = readme.read_text()
    assert "kept above" in first and "other" in first and bench.BEGIN in first and bench.END in first
    assert "| single_arm_over_peer | 5 | 4 | yes |" in first
    res["done_when"]["single_arm_over_peer"]["held"] = False
    bench.write_readme(readme, res)
    second = readme.read_text()
    assert second.count(bench.BEGIN) == 1 and "| single_arm_over_peer | 5 | 4 | no |" in second


def test_command_renders_readme_from_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    res = {"meta": _META, "rows": _rows(5000.0, 40000.0, 900.0, 1000.0), "done_when": {}}
    src = tmp_path / "bench.json"
    src.write_text(json.dumps(res))
    readme = tmp_path / "README.md"
    assert cli_main(["bench", "--from-json", str(src), "--readme", str(readme)]) == 0
    assert json.loads(capsys.readouterr().out)["rows"] == res["rows"]
    assert "**Vector env**" in readme.read_text()


@needs_extra("bench")
def test_single_rows_against_the_peer_in_one_run() -> None:
    rows = bench.single_rows(n_steps=60, repeats=1)
    by_env = {r["env"]: r for r in rows}
    assert set(by_env) == {bench.PEER_ID, *bench.IDS}
    assert by_env[bench.PEER_ID]["ratio_to_peer"] == 1.0
    for r in rows:
        assert r["steps_per_s"] > 0.0 and len(r["runs_steps_per_s"]) == 1
        assert r["sim_s_per_wall_s"] == pytest.approx(r["steps_per_s"] * (1e-4 if r["env"] == bench.PEER_ID
                                                                           else 1e-3))


@pytest.mark.parametrize("env_id", bench.IDS)
def test_kernel_alone_is_warmed_up_before_it_is_timed(env_id: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernel-alone rate replays every timed vector step once, after one untimed warm-up call
    (a first call compiles or loads the kernel from the cache; timing it would lower the rate)."""
    from ehagym.physics import arm_kernels, eha_kernels

    kernels, name = (arm_kernels, "arm_step_batch") if "Arm" in env_id else (eha_kernels, "eha_step_batch")
    real, calls = getattr(kernels, name), []

    def counted(x, u, load, *args, **kw):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls.append(x.shape)
        return real(x, u, load, *args, **kw)

    monkeypatch.setattr(kernels, name, counted)
    wall, k_wall, sim, cpu = bench._vector_run(env_id, 2, "random", 1, 3, kernel_too=True)
    assert len(calls) == 3 + 1 and calls[0] == sim.x.shape
    assert wall > 0.0 and k_wall > 0.0 and cpu >= 0.0
    monkeypatch.setattr(kernels, name, real)
    calls.clear()
    bench._vector_run(env_id, 2, "random", 1, 3, kernel_too=False)
    assert calls == []
