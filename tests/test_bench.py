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


def _rows(single: float, track: float, rand: float, kern: float, peer: float = 1000.0,
          effects: tuple[float, float] | None = None) -> list[dict]:
    """Fake rows; ``effects`` = (single, vector N = 256 tracking) rates with the effects on."""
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
        rows.append({"group": "vector", "name": f"{arm} N=256 {mode} 2 thread(s)", "env": arm, "n_envs": 256,
                     "actions": mode, "threads": 2, "steps_per_s": rate, "sim_s_per_wall_s": rate * 1e-3})
    if effects is not None:
        fx = {"dead_band": 0.1, "actuation_delay": 1}
        rows.insert(0, {"group": "single", "name": f"{arm} effects on", "env": arm, "effects": fx,
                        "steps_per_s": effects[0], "sim_s_per_wall_s": effects[0] * 1e-3,
                        "runs_steps_per_s": [effects[0]], "ratio_to_peer": effects[0] / peer})
        rows.insert(0, {"group": "vector", "name": "vector effects on", "env": arm, "n_envs": 256,
                        "actions": "tracking", "threads": 2, "effects": fx, "steps_per_s": effects[1],
                        "sim_s_per_wall_s": effects[1] * 1e-3})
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


def test_effects_rows_against_the_effects_off_rows_of_the_same_run() -> None:
    """The effects-on rows count only in their own targets, whatever their place among the rows."""
    d = bench.done_when(_rows(single=5000.0, track=40000.0, rand=900.0, kern=1000.0,
                              effects=(4000.0, 20000.0)))
    assert d["single_arm_effects_over_off"] == {"value": 0.8, "target": 0.7, "held": True}
    assert d["vector256_effects_over_off"] == {"value": 0.5, "target": 0.7, "held": False}
    assert d["single_arm_over_peer"]["value"] == 5.0
    assert d["vector256_tracking_2threads_over_peer"]["value"] == 40.0
    assert "single_arm_effects_over_off" not in bench.done_when(_rows(5000.0, 40000.0, 900.0, 1000.0))
    res = {"meta": _META, "rows": _rows(5000.0, 40000.0, 900.0, 1000.0, effects=(4000.0, 20000.0))}
    res["done_when"] = d
    text = bench.markdown(res)
    assert "(every effect on at its nominal value: dead_band 0.1, actuation_delay 1;" in text
    assert "| vector ehagym/HydraulicArm-v0 N=256 tracking 2 thread(s) | 40,000 | 20,000 | 0.50 |" in text
    assert "| single ehagym/HydraulicArm-v0 | 5,000 | 4,000 | 0.80 |" in text
    assert "| ehagym/HydraulicArm-v0 | tracking | 2 | - | - | 40,000 | - | 40.0 |" in text


def test_nominal_effects_turn_every_effect_on() -> None:
    """Every field of EffectsConfig has its nominal value in RANGES, and the bench rows set all of them."""
    import dataclasses

    from ehagym.scenario.effects import RANGES, EffectsConfig, effects_config

    fx = bench.nominal_effects()
    assert list(fx) == [f.name for f in dataclasses.fields(EffectsConfig)]
    assert fx == {k: RANGES[k][0] for k in fx}
    assert effects_config(fx).on and not EffectsConfig().on


def test_vector_rows_time_the_effects_case_with_every_effect_on(monkeypatch: pytest.MonkeyPatch) -> None:
    """The effects case runs alternately off and on (the on runs with every effect on), each its own row.

    It runs ``REPEATS`` times each, the other cases ``VECTOR_REPEATS`` times.
    """
    from ehagym.scenario.effects import EffectsConfig

    arm = bench.IDS[0]
    monkeypatch.setattr(bench, "IDS", (arm,))
    monkeypatch.setattr(bench, "VECTOR_NS", (256,))
    monkeypatch.setattr(bench, "THREADS", (2,))
    monkeypatch.setattr(bench, "VECTOR_REPEATS", 2)
    monkeypatch.setattr(bench, "REPEATS", 3)
    real, seen = bench._vector_run, []

    def recorded(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        out = real(*args, **kw)
        seen.append((args[2], kw.get("effects"), out[2].cfg.effects.to_dict()))
        return out

    monkeypatch.setattr(bench, "_vector_run", recorded)
    rows = bench.vector_rows(budget=2560)
    fx = bench.nominal_effects()
    assert [s[:2] for s in seen] == [("tracking", None), ("tracking", fx)] * 3 + [("random", None)] * 2
    off = EffectsConfig().to_dict()
    assert all(got == (fx if want else off) for _, want, got in seen)
    on = [r for r in rows if r.get("effects")]
    assert len(on) == 1 and on[0]["effects"] == fx and on[0]["group"] == "vector"
    assert (on[0]["n_envs"], on[0]["actions"], on[0]["threads"], on[0]["steps"]) == (256, "tracking", 2, 10)
    assert len(on[0]["runs_steps_per_s"]) == 3 and len(rows[0]["runs_steps_per_s"]) == 3
    assert [r["group"] for r in rows] == ["vector", "kernel", "vector", "vector", "kernel"]
    d = bench.done_when(rows)
    ratio = on[0]["steps_per_s"] / rows[0]["steps_per_s"]
    assert d["vector256_effects_over_off"]["value"] == pytest.approx(ratio)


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
    assert [r["env"] for r in rows] == [bench.PEER_ID, *bench.IDS, bench.IDS[0]]
    assert [r.get("effects") for r in rows] == [None, None, None, bench.nominal_effects()]
    assert rows[0]["ratio_to_peer"] == 1.0
    assert "single_arm_effects_over_off" in bench.done_when(rows)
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


def test_the_committed_in_process_comparison_supports_the_five_percent_statement() -> None:
    """``benchmarks/README.md``'s reading of ``results/compare_in_process_staged_step.json``."""
    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    path = results / "compare_in_process_staged_step.json"
    d = json.loads(path.read_text(encoding="utf-8"))
    rows = d["rows"]
    kinds = {name.split()[0] for name in rows}
    assert kinds == {"single", "vector", "kernel"} and len(rows) == 38
    assert d["meta"]["A"]["commit"].startswith("01d20f9") and not d["meta"]["B"]["uncommitted_changes"]
    paired = {name: r["paired_median"] for name, r in rows.items()}
    assert all(r["pairs"] == 40 for r in rows.values())
    assert min(paired.values()) >= 0.974 - 5e-4  # no row slower by more than 2.6 %
    outside = [name for name, v in paired.items() if abs(v - 1.0) > 0.05]
    assert outside == ["kernel ehagym/EHA-v0 N=256 random 2 threads"] and paired[outside[0]] > 1.0
    n1 = [v for name, v in paired.items() if " N=1 " in name]
    assert len(n1) == 8 and 0.99 <= min(n1) and max(n1) <= 1.006
