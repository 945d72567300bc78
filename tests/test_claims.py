"""The README's and docs' results tables and comparative sentences are what the committed data gives."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLAIMS = ROOT / "docs" / "claims.py"


def _check(readme: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CLAIMS), "--check", "--readme", str(readme)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


RESULTS = ROOT / "docs" / "results.md"


def test_readme_and_results_are_generated_from_the_results():
    hint = "differs from docs/claims.py's output; run `python docs/claims.py`\n"
    for res in (_check(ROOT / "README.md"), _doc_check(RESULTS)):
        assert res.returncode == 0, hint + res.stdout[-4000:] + res.stderr[-2000:]


def test_the_readme_is_a_front_door_with_the_headline_verdicts(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    assert re.findall(r"<!-- claims:(\w+) -->", text) == ["headline", "bench_real"]
    block = re.search(r"<!-- claims:headline -->\n(.*?)<!-- /claims:headline -->", text, re.S)
    assert "not separated" in block.group(1) and "ranked higher" in block.group(1)
    readme = tmp_path / "README.md"
    readme.write_text(text.replace("not separated", "`blf_dsc` ranked higher", 1), encoding="utf-8")
    res = _check(readme)
    assert res.returncode == 1 and "from the data" in res.stdout


def test_a_hand_edited_number_fails(tmp_path):
    text = RESULTS.read_text(encoding="utf-8")
    block = re.search(r"<!-- claims:verdicts -->\n(.*?)<!-- /claims:verdicts -->", text, re.S)
    assert block, "docs/results.md has no verdicts block"
    num = re.search(r"\d+\.\d+", block.group(1))
    edited = text[: block.start(1) + num.start()] + "9" + text[block.start(1) + num.start():]
    doc = tmp_path / "results.md"
    doc.write_text(edited, encoding="utf-8")
    res = _doc_check(doc)
    assert res.returncode == 1 and "from the data" in res.stdout


def test_the_contradicted_sentences_are_gone():
    text = (ROOT / "README.md").read_text(encoding="utf-8") + RESULTS.read_text(encoding="utf-8")
    for sentence in ("QLF-DOB's e_max is even slightly lower", "BLF-DSC does win on randomized plants",
                     "every working controller\nneeds the same", "every working controller needs the same"):
        assert sentence not in text


def test_docs_evaluation_tuning_block_is_generated(tmp_path):
    doc = ROOT / "docs" / "evaluation.md"
    res = subprocess.run([sys.executable, str(CLAIMS), "--check", "--doc", str(doc)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, "run `python docs/claims.py`\n" + res.stdout[-4000:] + res.stderr[-2000:]
    text = doc.read_text(encoding="utf-8")
    block = re.search(r"<!-- claims:tuning -->\n(.*?)<!-- /claims:tuning -->", text, re.S)
    assert block and block.group(1).strip(), "docs/evaluation.md has no generated tuning block"
    edited = tmp_path / "evaluation.md"
    edited.write_text(text.replace(block.group(1), block.group(1) + "BLF-DSC wins.\n"), encoding="utf-8")
    res = subprocess.run([sys.executable, str(CLAIMS), "--check", "--doc", str(edited)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1


def test_the_random_search_scripts_and_their_citations_are_gone():
    for f in ("tune_arm.py", "tune_controllers.py"):
        assert not (ROOT / "benchmarks" / f).exists()
    for doc in ("README.md", "docs/results.md", "docs/controllers.md", "docs/evaluation.md"):
        text = (ROOT / doc).read_text(encoding="utf-8")
        assert "tune_arm" not in text and "tune_controllers" not in text, doc


def _doc_check(doc: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CLAIMS), "--check", "--doc", str(doc)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_rl_bench_table_is_generated_and_a_hand_edit_fails(tmp_path):
    text = RESULTS.read_text(encoding="utf-8")
    block = re.search(r"<!-- claims:rl_bench -->\n(.*?)<!-- /claims:rl_bench -->", text, re.S)
    assert block, "docs/results.md has no rl_bench block (models/benchmark/paired_bench.json)"
    row = re.search(r"\| `models/residual_pi_sac_bench` \| `pi` \| \d+ \| ([+-]\d+\.\d+)", block.group(1))
    assert row, "the paired table has no row for the residual on PI"
    at = block.start(1) + row.start(1)
    edited = text[:at] + ("-" if text[at] == "+" else "+") + text[at + 1:]
    doc = tmp_path / "results.md"
    doc.write_text(edited, encoding="utf-8")
    res = _doc_check(doc)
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


def test_single_studies_are_listed_as_data_without_a_ranking():
    """Every study.json kept under benchmarks/results/tuning has its row, and no sentence ranks them."""
    claims = _claims_module()
    studies = claims.tuning_studies()
    text = claims.tuning(studies)
    folders = {p.parent.relative_to(ROOT).as_posix()
               for p in (ROOT / "benchmarks" / "results" / "tuning").glob("**/*.study.json")}
    assert studies and folders == {r["_path"].rsplit("/", 1)[0] for r in studies}
    assert len([ln for ln in text.splitlines() if ln.startswith("| ") and "`" in ln]) == len(studies)
    assert "No ranking is drawn" in text
    for word in ("lowest", "ranked", " < ", "order"):
        assert word not in text, word
    assert not list((ROOT / "configs").glob("**/*.journal")), "study journals belong to benchmarks/results"
