"""The committed verdict files: their format, the protocol they claim, and every verdict the rule gives."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ehagym.evaluation import verdicts
from ehagym.evaluation.seeds import EVALUATION_SEEDS
from ehagym.evaluation.tuning import protocol
from ehagym.evaluation.tuning.objective import TV_LIMIT, TuneSettings
from ehagym.evaluation.tuning.plants import SETTINGS

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "docs" / "results" / "verdicts").glob("*.json"))


def test_every_committed_verdict_is_the_rule_applied_to_its_per_plant_values():
    assert {p.stem for p in FILES} <= set(SETTINGS)
    for path in FILES:
        v = json.loads(path.read_text())
        verdicts.validate_verdict(v)
        assert v["setting"] == path.stem
        assert verdicts.recompute_verdicts(v, lambda p: verdicts.load_per_plant(ROOT / p)) == [], path.stem


def test_every_committed_verdict_meets_the_protocol():
    for path in FILES:
        _meets_the_protocol(json.loads(path.read_text()))


def _meets_the_protocol(v: dict) -> None:
    p = v["protocol"]
    restarts, trials = protocol.REDUCED_BUDGETS.get(v["setting"], (protocol.RESTARTS, protocol.TRIALS))
    assert p["restarts"] >= restarts and trials <= p["trials_per_restart"] <= 300
    assert all(len(c["restarts"]) == p["restarts"] for c in v["controllers"].values())
    final, sel, train = set(p["final_seeds"]), set(p["selection_seeds"]), set(p["train_seeds"])
    assert len(final) >= 200 and len(sel) >= 96 and len(train) >= 32
    assert not final & (sel | train) and not sel & train
    assert final <= set(EVALUATION_SEEDS["protocol_final"])
    assert p["limits"]["tv_V_per_s"] == pytest.approx(TV_LIMIT)
    assert p["resamples"] >= 10_000
    for name, c in v["controllers"].items():
        pp = verdicts.load_per_plant(ROOT / c["per_plant"])
        assert [int(s) for s in pp.seeds] == p["final_seeds"], name
        lim = c["limits_on_final"]
        # what the file says about the limits on the final test is what its per-plant values say
        assert lim == protocol._limits_on(pp, TuneSettings()), name


def test_the_shipped_tuned_configs_are_the_winners_within_the_limits_and_only_those():
    """configs/controllers/tuned/<setting>/ holds exactly the protocol winners within the limits."""
    shipped = {p.relative_to(ROOT / "configs").as_posix()
               for p in (ROOT / "configs" / "controllers" / "tuned").glob("**/*.yaml")}
    want = set()
    for path in FILES:
        v = json.loads(path.read_text())
        for name, c in v["controllers"].items():
            within = c["limits_on_final"]["within"] and c["limits_on_final"]["plants_above"] == 0
            assert bool(c.get("promoted")) == within and bool(c.get("not_promoted")) != within, name
            if within:
                rel = c["promoted"].removeprefix("config:")
                assert rel == f"controllers/tuned/{v['setting']}/{name}.yaml"
                winner = ROOT / c["config"].removeprefix("config:")
                assert (ROOT / "configs" / rel).read_text() == winner.read_text(), rel
                want.add(rel)
    assert shipped == want


def test_promote_writes_the_winners_within_the_limits_and_removes_a_stale_config(tmp_path):
    src = ROOT / "docs" / "results" / "verdicts" / "bench.json"
    (tmp_path / "v").mkdir()
    (tmp_path / "v" / "bench.json").write_text(src.read_text())
    to = tmp_path / "tuned"
    to.mkdir()
    (to / "qlf_dob.yaml").write_text("controller: qlf_dob\n")  # a relay left by an earlier run
    doc = protocol.run_promote("bench", ROOT / "benchmarks" / "results" / "protocol" / "bench",
                               tmp_path / "v", to)
    assert sorted(p.name for p in to.iterdir()) == ["blf_dsc.yaml", "pi.yaml"]
    assert "not_promoted" in doc["controllers"]["qlf_dob"] and "promoted" not in doc["controllers"]["qlf_dob"]
    assert json.loads((tmp_path / "v" / "bench.json").read_text()) == doc


def test_the_verdict_blocks_are_generated_and_a_hand_edit_fails(tmp_path):
    import subprocess
    import sys

    claims = ROOT / "docs" / "claims.py"
    # the README's blocks are checked by tests/test_claims.py; docs/evaluation.md's here
    for doc, flag in ((ROOT / "docs" / "evaluation.md", "--doc"),):
        text = doc.read_text()
        start = text.index("<!-- claims:protocol -->")
        assert start < text.index("<!-- /claims:protocol -->")
        res = subprocess.run([sys.executable, str(claims), "--check", flag, str(doc)], cwd=ROOT,
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stdout[-2000:]
        edited = tmp_path / doc.name
        body = text.replace("<!-- claims:protocol -->\n", "<!-- claims:protocol -->\nBLF-DSC wins.\n", 1)
        edited.write_text(body)
        res = subprocess.run([sys.executable, str(claims), "--check", flag, str(edited)], cwd=ROOT,
                             capture_output=True, text=True)
        assert res.returncode == 1
