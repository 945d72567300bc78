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
