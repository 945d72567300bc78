"""Result-cache keys come from content: a controller rebuilt from changed files is a new run."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import yaml
from _extras import require_extra

from ehagym import registry
from ehagym.evaluation.runner import evaluate

ROOT = Path(__file__).resolve().parents[1]
ARM = "ehagym/HydraulicArm-v0"
KW = {"episode_length": 0.03}


def _eval(spec: str, out: Path) -> tuple[int, int, list]:
    res = evaluate([spec], ARM, [0], env_kwargs=KW, transient=0.01, workers=1, out=out, resume=True)
    return res.n_computed, res.n_reused, [e.to_dict() | {"wall_time_s": 0.0} for e in res.episodes]


def test_named_controller_key_follows_its_config_file(tmp_path):
    cfg = tmp_path / "pi.yaml"
    cfg.write_text(yaml.safe_dump({"k_p": 100.0}), encoding="utf-8")
    a = registry.fingerprint("pi", str(cfg))
    os.utime(cfg, ns=(1, 1))  # a new timestamp, the same content: the same key
    assert registry.fingerprint("pi", str(cfg)) == a
    cfg.write_text(yaml.safe_dump({"k_p": 50.0}), encoding="utf-8")
    assert registry.fingerprint("pi", str(cfg)) != a
    assert registry.fingerprint("pi") != registry.fingerprint("pi_tuned")
    assert registry.fingerprint("pi", {"k_p": 50.0}) != registry.fingerprint("pi")


def test_overwritten_model_is_recomputed_on_resume(tmp_path):
    require_extra("rl")
    model = tmp_path / "model"
    shutil.copytree(ROOT / "models" / "residual_pi_sac", model)
    spec, out = f"residual:{model}", tmp_path / "out"
    computed, reused, first = _eval(spec, out)
    assert (computed, reused) == (1, 0)
    assert _eval(spec, out)[:2] == (0, 1)  # unchanged files: the episode is reused
    # overwrite the weights in place (same path, same size class): the key changes, it is recomputed
    shutil.copyfile(ROOT / "models" / "residual_pi_sac_120k" / "model.zip", model / "model.zip")
    computed, reused, second = _eval(spec, out)
    assert (computed, reused) == (1, 0)
    assert second != first  # other weights, another episode
    # the normalization statistics are part of the controller too
    shutil.copyfile(ROOT / "models" / "residual_pi_sac_120k" / "vecnormalize.pkl", model / "vecnormalize.pkl")
    assert _eval(spec, out)[:2] == (1, 0)


def test_episode_files_that_do_not_match_their_path_or_checksum_are_recomputed(tmp_path):
    import json

    from ehagym.evaluation import cache

    out = tmp_path / "out"
    _, _, first = _eval("pi", out)
    path = cache.episode_path(out, "pi", 0)
    good = path.read_text(encoding="utf-8")
    assert _eval("pi", out)[:2] == (0, 1)

    def tampered(edit) -> str:
        d = json.loads(good)
        edit(d)
        return json.dumps(d)

    def scale_e_max(d):
        d["result"]["actuators"][0]["e_max"] *= 100

    def other_seed(d):
        d["result"]["seed"] = 1

    def other_label(d):
        d["result"]["controller"] = "blf_dsc"

    def old_format(d):
        del d["sha256"]

    def rehashed_seed(d):  # a consistent file, but for another seed than its path's
        d["result"]["seed"] = 1
        d["sha256"] = cache.checksum(d["run_key"], d["result"])

    edits = (scale_e_max, other_seed, other_label, old_format, rehashed_seed)
    for text in ("[1, 2]", "{}", "not json", *(tampered(e) for e in edits)):
        path.write_text(text, encoding="utf-8")
        computed, reused, again = _eval("pi", out)
        assert (computed, reused) == (1, 0), text[:80]
        assert again == first
        d = json.loads(path.read_text(encoding="utf-8"))  # rewritten whole (its wall time is new)
        assert d["sha256"] == cache.checksum(d["run_key"], d["result"])
        assert d["result"] | {"wall_time_s": 0} == json.loads(good)["result"] | {"wall_time_s": 0}
