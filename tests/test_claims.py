"""The README's results tables and comparative sentences are what the committed data gives."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CLAIMS = ROOT / "docs" / "claims.py"


def _check(readme: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CLAIMS), "--check", "--readme", str(readme)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_readme_is_generated_from_the_results():
    res = _check(ROOT / "README.md")
    hint = "README differs from docs/claims.py's output; run `python docs/claims.py`\n"
    assert res.returncode == 0, hint + res.stdout[-4000:] + res.stderr[-2000:]


def test_a_hand_edited_number_fails(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- claims:verdicts -->\n(.*?)<!-- /claims:verdicts -->", text, re.S)
    assert block, "README has no verdicts block"
    num = re.search(r"\d+\.\d+", block.group(1))
    edited = text[: block.start(1) + num.start()] + "9" + text[block.start(1) + num.start():]
    readme = tmp_path / "README.md"
    readme.write_text(edited, encoding="utf-8")
    res = _check(readme)
    assert res.returncode == 1 and "from the data" in res.stdout


def test_the_contradicted_sentences_are_gone():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for sentence in ("QLF-DOB's e_max is even slightly lower", "BLF-DSC does win on randomized plants",
                     "every working controller\nneeds the same", "every working controller needs the same"):
        assert sentence not in text


def test_docs_controllers_tuning_block_is_generated(tmp_path):
    doc = ROOT / "docs" / "controllers.md"
    res = subprocess.run([sys.executable, str(CLAIMS), "--check", "--doc", str(doc)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, "run `python docs/claims.py`\n" + res.stdout[-4000:] + res.stderr[-2000:]
    text = doc.read_text(encoding="utf-8")
    block = re.search(r"<!-- claims:tuning -->\n(.*?)<!-- /claims:tuning -->", text, re.S)
    assert block and block.group(1).strip(), "docs/controllers.md has no generated tuning block"
    edited = tmp_path / "controllers.md"
    edited.write_text(text.replace(block.group(1), block.group(1) + "BLF-DSC wins.\n"), encoding="utf-8")
    res = subprocess.run([sys.executable, str(CLAIMS), "--check", "--doc", str(edited)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1


def test_the_random_search_scripts_and_their_citations_are_gone():
    for f in ("tune_arm.py", "tune_controllers.py"):
        assert not (ROOT / "benchmarks" / f).exists()
    for doc in ("README.md", "docs/controllers.md", "docs/evaluation.md"):
        text = (ROOT / doc).read_text(encoding="utf-8")
        assert "tune_arm" not in text and "tune_controllers" not in text, doc


def _doc_check(doc: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CLAIMS), "--check", "--doc", str(doc)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_rl_bench_table_is_generated_and_a_hand_edit_fails(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- claims:rl_bench -->\n(.*?)<!-- /claims:rl_bench -->", text, re.S)
    assert block, "README has no rl_bench block (models/benchmark/paired_bench.json)"
    row = re.search(r"\| `models/residual_pi_sac_bench` \| `pi` \| \d+ \| ([+-]\d+\.\d+)", block.group(1))
    assert row, "the paired table has no row for the residual on PI"
    at = block.start(1) + row.start(1)
    edited = text[:at] + ("-" if text[at] == "+" else "+") + text[at + 1:]
    readme = tmp_path / "README.md"
    readme.write_text(edited, encoding="utf-8")
    res = _check(readme)
    assert res.returncode == 1 and "from the data" in res.stdout


def test_docs_rl_blocks_are_generated(tmp_path):
    doc = ROOT / "docs" / "rl.md"
    res = _doc_check(doc)
    assert res.returncode == 0, "run `python docs/claims.py`\n" + res.stdout[-4000:] + res.stderr[-2000:]
    text = doc.read_text(encoding="utf-8")
    for name in ("rl_bench", "rl_grid", "rl_train"):
        block = re.search(rf"<!-- claims:{name} -->\n(.*?)<!-- /claims:{name} -->", text, re.S)
        assert block and block.group(1).strip(), f"docs/rl.md has no generated {name} block"
        edited = tmp_path / "rl.md"
        edited.write_text(text.replace(block.group(1), block.group(1) + "The residual wins.\n"),
                          encoding="utf-8")
        assert _doc_check(edited).returncode == 1, name


def _claims_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("claims_under_test", CLAIMS)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _study(controller: str, j_held: float, trials: int, group: tuple | None, promoted: bool,
           seed: int = 0) -> dict:
    folder = "configs/controllers/tuned/bench" if promoted else "benchmarks/results/tuning/bench_x"
    return {"setting": "bench", "controller": controller, "n_trials": trials, "seed": seed,
            "sampler": {"name": "TPESampler"}, "best_params": {"k": 1.0}, "best_slot": 7,
            "rescore": [{"slot": 7, "failed_plants": []}],
            "edge_hits": [], "best_train_value": j_held, "best_value": j_held, "winner_is_default": False,
            "default": {"train_value": 20.0, "rescore_value": 20.0, "failed_plants": []},
            "objective": {"settings": {"w": 1}}, "box": {"params": {"k": {"low": 1.0, "high": 2.0}}},
            "wall_time_s": 60.0, "heldout_seeds": [1, 2], "_promoted": promoted, "_group": group,
            "_path": f"{folder}/{controller}.study.json"}


def test_repeated_studies_get_their_own_ranking_and_say_whether_the_order_moved():
    """Studies resumed to a larger budget, or rerun with another sampler seed, all three alike."""
    claims = _claims_module()
    promoted = [_study("pi", 10.0, 200, None, True), _study("qlf_dob", 15.0, 200, None, True),
                _study("blf_dsc", 2.0, 200, None, True)]
    b400 = ("budget", 400)
    moved = [_study("pi", 10.0, 400, b400, False), _study("qlf_dob", 5.0, 400, b400, False),
             _study("blf_dsc", 1.9, 400, b400, False)]
    text = claims.tuning(promoted + moved)
    assert "* **bench** (200 trials each): lowest re-score J BLF-DSC 2.00; PI 10.0" in text
    assert "resumed to 400 trials each" in text
    assert "from 200 to 400 trials: PI 10.0 -> 10.0, QLF-DOB 15.0 -> 5.00" in text
    assert ("a different order than at 200 trials: BLF-DSC < PI < QLF-DOB there, "
            "BLF-DSC < QLF-DOB < PI here") in text
    s1 = ("seed", 1)
    same = [_study(c, j, 200, s1, False, seed=1)
            for c, j in (("pi", 9.0), ("qlf_dob", 14.0), ("blf_dsc", 1.9))]
    text = claims.tuning(promoted + same)
    assert "sampler seed 1, 200 trials each" in text and "with sampler seed 0 -> 1: PI 10.0 -> 9.00" in text
    assert "; the same order." in text
    # an unfinished resume, or a rerun with another budget, is an error, not a ranking
    short = [_study("pi", 9.0, 400, b400, False), _study("qlf_dob", 14.0, 310, b400, False)]
    with pytest.raises(ValueError, match="should hold studies of 400 trials"):
        claims.tuning(promoted + short)
    with pytest.raises(ValueError, match="with sampler seed 1"):
        claims.tuning(promoted + [_study("pi", 9.0, 200, s1, False, seed=1),
                                  _study("qlf_dob", 9.0, 200, s1, False)])


def test_the_bench_order_sentence_holds_in_every_committed_repeat():
    """docs/evaluation.md says the bench order holds across the equal-effort repeats: check it on the data."""
    text = (ROOT / "docs" / "evaluation.md").read_text(encoding="utf-8")
    assert "`bench` order holds" in text
    studies = [r for r in _claims_module().tuning_studies() if r["setting"] == "bench"]
    groups = {None if r["_promoted"] else r["_group"] for r in studies if r["_promoted"] or r["_group"]}
    assert {("budget", 400), ("seed", 1)} <= groups
    orders = {g: [r["controller"] for r in sorted(studies, key=lambda r: r["best_value"])
                  if (r["_promoted"] if g is None else r["_group"] == g)] for g in groups}
    assert all(o == ["blf_dsc", "pi", "qlf_dob"] for o in orders.values()), orders
