"""The paper's experiment (Sec. IV) in simulation: Table II and Figs. 5-10.

Setup: ``ehagym/HydraulicArm-v0`` with the nominal plant (no parameter randomization), the paper's
references ``y_1d = 29 sin(1.4 pi t) mm`` (upper arm) and ``y_2d = 29 sin(2 pi t) mm`` (forearm),
a 1 kg payload disc on the forearm tip and no extra tip load, each controller of
``CONTROLLERS`` run once per sensor setting:

``ideal``
    Measured signals equal the true ones.
``encoder8bit``
    The bench's 8-bit relative joint encoders (1.4 deg per count) and a filtered-difference
    velocity (``ehagym.scenario.sensors.PRESETS["encoder8bit"]``).

The indices are computed on the true tracking error over ``t >= TRANSIENT`` (see
:mod:`ehagym.evaluation.metrics`). Outputs in ``DIR``: ``table2.json``
(``{"setting": {setting: {controller: {arm: {index: value}}}}}``), ``table2.md`` (beside the
paper's Table II), ``summary_<setting>.json`` (full results) and PNG figures
``figures/<setting>/fig5_tracking_errors.png`` ... ``fig10_parameter_estimates.png`` drawn from
the env info and the controllers' ``log()``.
"""

from __future__ import annotations

import copy
import json
import os
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ehagym.evaluation import executors
from ehagym.evaluation.metrics import METRICS
from ehagym.evaluation.runner import EvaluationResult, atomic_write_text, evaluate

__all__ = [
    "ARMS",
    "ENV_ID",
    "PAPER_TABLE2",
    "SETTINGS",
    "TABLE2_KEYS",
    "default_controllers",
    "draw_figures",
    "markdown",
    "paper_column",
    "reproduce",
    "setting_extra_controllers",
    "table2",
    "tuned_studies",
]

ENV_ID = "ehagym/HydraulicArm-v0"
# ``CONTROLLERS``, ``SETTING_EXTRA_CONTROLLERS``, ``TUNED_STUDIES`` and ``PAPER_COLUMN`` are read,
# on access, from the controllers' declarations (the ``reproduce`` field of each
# :class:`ehagym.registry.ControllerFactory`): :func:`default_controllers` and the functions after it.
ARMS = ("upper", "fore")
#: Episode length [s] (about 7 periods of the 0.7 Hz upper-arm reference) and metric transient [s].
EPISODE_LENGTH = 10.0
TRANSIENT = 0.5
SEED = 0

#: Env kwargs common to both settings: nominal plant (``configs/paper.yaml``, whose arm carries the
#: paper's 1 kg payload disc), the paper's references, no tip load.
BASE_ENV_KWARGS: dict[str, Any] = {
    "randomize": False,
    "reference": "paper",
    "tip_load": None,
    "episode_length": EPISODE_LENGTH,
}
#: The two sensor settings (env kwargs on top of :data:`BASE_ENV_KWARGS`).
SETTINGS: dict[str, dict[str, Any]] = {
    "ideal": {"sensors": "ideal"},
    "encoder8bit": {"sensors": "encoder8bit"},
}
#: ``table2.json`` index -> (metric of :mod:`metrics`, display factor).
TABLE2_KEYS: dict[str, tuple[str, float]] = {
    "e_max_mm": ("e_max", 1e3),
    "mu_e_mm": ("mu_e", 1e3),
    "sigma_e_mm": ("sigma_e", 1e3),
    "x3bar_max_bar": ("x3bar_max", 1e-5),
    "x3bar_min_bar": ("x3bar_min", 1e-5),
    "x3bar_prime_min_bar": ("x3bar_prime_min", 1e-5),
    "rmse_mm": ("rmse", 1e3),
    "z1_violation_fraction": ("z1_violation_fraction", 1.0),
}

#: Table II of the paper (bench experiment): column -> arm -> index. Only a comparison column.
PAPER_TABLE2: dict[str, dict[str, dict[str, float]]] = {
    "PI": {
        "upper": {"e_max_mm": 3.69, "mu_e_mm": 0.06, "sigma_e_mm": 1.21, "x3bar_max_bar": 41.92,
                  "x3bar_prime_min_bar": -67.40},
        "fore": {"e_max_mm": 3.41, "mu_e_mm": 0.02, "sigma_e_mm": 1.49, "x3bar_max_bar": 27.37,
                 "x3bar_prime_min_bar": -44.02},
    },
    "QLFDOB": {
        "upper": {"e_max_mm": 2.17, "mu_e_mm": 0.14, "sigma_e_mm": 1.29, "x3bar_max_bar": 28.16,
                  "x3bar_prime_min_bar": -45.28},
        "fore": {"e_max_mm": 2.86, "mu_e_mm": 0.11, "sigma_e_mm": 1.53, "x3bar_max_bar": 20.62,
                 "x3bar_prime_min_bar": -33.16},
    },
    "Proposed": {
        "upper": {"e_max_mm": 0.94, "mu_e_mm": 0.16, "sigma_e_mm": 0.47, "x3bar_max_bar": 23.28,
                  "x3bar_prime_min_bar": -37.44},
        "fore": {"e_max_mm": 1.17, "mu_e_mm": 0.16, "sigma_e_mm": 0.59, "x3bar_max_bar": 18.10,
                 "x3bar_prime_min_bar": -29.10},
    },
}
def _roles() -> list[tuple[str, Any]]:
    """``(name, Reproduction)`` of every registered controller that declares one, in table order."""
    from ehagym import registry

    cols = list(PAPER_TABLE2)
    roles = [(n, f.reproduce) for n, f in registry.factories().items() if f.reproduce is not None]
    return sorted(roles, key=lambda r: (cols.index(r[1].column) if r[1].column in cols else len(cols), r[0]))


def default_controllers() -> tuple[str, ...]:
    """``CONTROLLERS``: the controllers run in every setting, in Table II's column order, then by name.

    ``pi`` with the paper's gains (the paper's baseline) and ``pi_tuned`` beside it, ...,
    ``blf_dsc`` the tuned proposed controller (:func:`tuned_studies`).
    """
    return tuple(n for n, r in _roles() if r.settings is None)


def setting_extra_controllers() -> dict[str, tuple[str, ...]]:
    """``SETTING_EXTRA_CONTROLLERS``: setting -> controllers run in that setting only (default list only).

    In ``encoder8bit`` also ``blf_dsc_bench``, BLF-DSC with the barrier widened to 3 mm for the
    encoder's ~1 mm counts (``docs/controllers.md``); ``blf_dsc`` stays the ideal-sensor tuning.
    """
    extra: dict[str, tuple[str, ...]] = {}
    for n, r in _roles():
        for setting in r.settings or ():
            extra[setting] = (*extra.get(setting, ()), n)
    return extra


def tuned_studies() -> dict[str, str]:
    """``TUNED_STUDIES``: controller -> the tuning study whose committed config it runs with.

    Per setting, ``configs/controllers/tuned/<setting>/<study>.yaml`` (written by ``ehagym tune``)
    when there is one; ``pi`` keeps the paper's gains (the paper's baseline).
    """
    return {n: r.study for n, r in _roles() if r.study is not None}


def paper_column() -> dict[str, str]:
    """``PAPER_COLUMN``: controller -> the paper's Table II column it is compared with."""
    return {n: r.column for n, r in _roles()}


_DERIVED = {"CONTROLLERS": default_controllers, "SETTING_EXTRA_CONTROLLERS": setting_extra_controllers,
            "TUNED_STUDIES": tuned_studies, "PAPER_COLUMN": paper_column}


def __getattr__(name: str) -> Any:
    if name in _DERIVED:
        return _DERIVED[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def table2(result: EvaluationResult) -> dict[str, dict[str, dict[str, float | None]]]:
    """Table II indices of one setting: ``{controller: {arm: {index: value}}}`` in mm / bar.

    A failed episode gives its reason under ``"failed"``, and ``None`` for every index unless
    the env terminated it after the metric window began (then the indices of the part that ran).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for label in result.controllers:
        ep = result.episode(label, result.seeds[0])
        arms: dict[str, dict[str, Any]] = {}
        for i, arm in enumerate(ARMS):
            if not ep.actuators:
                arms[arm] = {k: None for k in TABLE2_KEYS}
            else:
                m = ep.actuators[i].as_dict()
                arms[arm] = {k: _finite(m[name] * scale) for k, (name, scale) in TABLE2_KEYS.items()}
            if ep.status != "ok":
                arms[arm]["failed"] = ep.reason
        out[label] = arms
    return out


def setting_configs(
    setting: str, names: Sequence[str], overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """Controller configs of a setting: the setting's tuned config (if committed) under ``overrides``.

    Returns
    -------
    (dict, dict)
        ``{controller: config overrides}`` for :func:`evaluate`, and ``{controller: source}`` with
        the shipped config each controller starts from (``controllers/tuned/<setting>/<study>.yaml``
        or its default ``controllers/<file>.yaml``), for ``table2.json["configs"]``.
    """
    import yaml

    from ehagym import registry
    from ehagym.configs import ROOT

    configs: dict[str, dict[str, Any]] = {}
    sources: dict[str, str] = {}
    studies = tuned_studies()
    for name in names:
        study = studies.get(name)
        tuned = ROOT / "controllers" / "tuned" / setting / f"{study}.yaml" if study else None
        cfg: dict[str, Any] = {}
        if tuned is not None and tuned.is_file():
            cfg = dict(yaml.safe_load(tuned.read_text(encoding="utf-8")) or {})
            sources[name] = f"controllers/tuned/{setting}/{study}.yaml"
        else:
            files = registry.config_files(name) if registry.parse_spec(name)[1] is None else ()
            sources[name] = "/".join(files[0].parts[-2:]) if files else name
        cfg.update(copy.deepcopy(dict((overrides or {}).get(name) or {})))
        if cfg:
            configs[name] = cfg
    return configs, sources


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.3f}" if abs(x) < 100 else f"{x:.1f}"
    return str(x)


def markdown(tables: Mapping[str, Mapping[str, Any]], meta: Mapping[str, Any]) -> str:
    """Markdown tables of the simulated indices beside the paper's Table II (experiment)."""
    lines = [
        "# Table II in simulation",
        "",
        f"`{meta['env_id']}`, nominal plant, paper sines, {meta['payload']} kg payload, "
        f"{meta['episode_length']} s episode, indices on the true error over t >= {meta['transient']} s. "
        "The last three columns are the paper's bench experiment (Table II) for comparison: "
        "PI ~ `pi`, QLFDOB ~ `qlf_dob`/`qlf_dob_matched`, Proposed ~ `blf_dsc`/`blf_dsc_paper` (and, with "
        "the encoder, `blf_dsc_bench`: BLF-DSC with its barrier widened to 3 mm for the ~1 mm counts). "
        "The paper gives no x3bar_min, RMS or violation share (`-`).",
        "",
    ]
    for setting, tab in tables.items():
        ctrls = list(tab)
        head = ["arm", "index", *ctrls, "paper PI", "paper QLFDOB", "paper Proposed"]
        lines += [f"## Setting `{setting}`", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for arm in ARMS:
            for key in TABLE2_KEYS:
                row = [arm, key] + [_fmt(tab[c][arm].get(key)) for c in ctrls]
                row += [_fmt(PAPER_TABLE2[col][arm].get(key)) for col in ("PI", "QLFDOB", "Proposed")]
                lines.append("| " + " | ".join(row) + " |")
        failed = [(c, tab[c][a]["failed"]) for c in ctrls for a in ARMS[:1] if "failed" in tab[c][a]]
        if failed:
            lines.append("")
            lines += [f"- `{c}` failed: {r}" for c, r in failed]
        lines.append("")
    return "\n".join(lines)


# ---- figures ------------------------------------------------------------------------------------


def _log_keys(log: Mapping[str, Any], pattern: str) -> list[str]:
    rx = re.compile(pattern)
    return sorted((k for k in log if rx.fullmatch(k)), key=lambda k: [int(t) if t.isdigit() else t
                                                                     for t in re.split(r"(\d+)", k)])


def draw_figures(result: EvaluationResult, folder: Path) -> dict[str, Path]:
    """Figures like the paper's Figs. 5-10 for one setting (from the traces and controller logs)."""
    from ehagym.evaluation.plots import time_series

    folder.mkdir(parents=True, exist_ok=True)
    seed = result.seeds[0]
    tr = {c: result.traces[(c, seed)] for c in result.controllers if (c, seed) in result.traces}
    arm_names = ["upper arm (y_1)", "forearm (y_2)"]
    files: dict[str, Path] = {}
    # Figs. 5-6 compare the controllers that completed the episode; a failed one is named in the title
    ok = {c: v for c, v in tr.items() if result.episode(c, seed).status == "ok"}
    failed = [c for c in result.controllers if c not in ok]
    note = f" (failed, not shown: {', '.join(failed)})" if failed else ""
    series = {c: (t.t, t.e) for c, (t, _) in ok.items()}
    files["fig5"] = time_series(series, folder / "fig5_tracking_errors.png", ylabel="e [mm]", scale=1e3,
                                title="Fig. 5: position tracking errors (true)" + note, panel_names=arm_names)
    series = {c: (t.t, t.x3bar) for c, (t, _) in ok.items()}
    any_tr = next(iter(tr.values()))[0] if tr else None
    bands = None
    if any_tr is not None and any_tr.x3bar_upper is not None:
        hi = any_tr.x3bar - any_tr.x3bar_upper  # the bounds themselves
        lo = any_tr.x3bar + any_tr.x3bar_lower
        bands = [(float(lo[0, i]) * 1e-5, float(hi[0, i]) * 1e-5) for i in range(hi.shape[1])]
    files["fig6"] = time_series(series, folder / "fig6_load_pressures.png", ylabel="x3bar [bar]", scale=1e-5,
                                title="Fig. 6: load pressures p_a - v p_b (dashed: bounds)" + note,
                                panel_names=arm_names, bands=bands)

    def keyed(ctrls: Sequence[str], pattern: str) -> list[tuple[str, list[str]]]:
        out = []
        for c in ctrls:
            if c in tr:
                keys = _log_keys(tr[c][1], pattern)
                if keys:
                    out.append((c, keys))
        return out

    def log_t(c: str, key: str) -> np.ndarray:
        n = np.asarray(tr[c][1][key]).shape[0]
        return (np.arange(n) + 1.0) * tr[c][0].dt

    def per_signal(ctrls: Sequence[str], pattern: str, name: str, title: str, ylabel: str) -> None:
        """One figure per controller: a panel per signal (they differ in unit), a line per arm."""
        for c, keys in keyed(ctrls, pattern):
            log = tr[c][1]
            tt = log_t(c, keys[0])
            data = {arm: (tt, np.stack([np.asarray(log[k], dtype=float).reshape(len(tt), -1)[:, i]
                                        for k in keys], axis=1))
                    for i, arm in enumerate(("upper arm", "forearm"))}
            files[f"{name}_{c}"] = time_series(data, folder / f"{name}_{c}.png", ylabel=ylabel,
                                               title=f"{title} ({c})", panel_names=keys)

    per_signal(("blf_dsc", "blf_dsc_paper"), r"S_?\d", "fig7_surface_errors",
               "Fig. 7: dynamic-surface (filter) errors S_i", "S_i [SI]")
    per_signal(("qlf_dob", "qlf_dob_matched"), r"(d_?alpha_?\d(_dot)?|alpha_?\d_?dot)", "fig8_alpha_dot",
               "Fig. 8: virtual-control derivatives of QLF-DOB", "alpha_i dot [SI]")
    # Fig. 9: one panel per arm, one line per controller that estimates the disturbance
    found = keyed(("blf_dsc", "blf_dsc_paper", "qlf_dob", "qlf_dob_matched"), r"d_?hat")
    if found:
        data = {c: (log_t(c, keys[0]), np.asarray(tr[c][1][keys[0]], dtype=float)) for c, keys in found}
        files["fig9_disturbance"] = time_series(data, folder / "fig9_disturbance.png", ylabel="d_hat [m/s^2]",
                                                title="Fig. 9: disturbance estimates", panel_names=arm_names)
    per_signal(("blf_dsc", "blf_dsc_paper"), r"theta_?hat_?\d", "fig10_parameter_estimates",
               "Fig. 10: parameter estimates (b, beta_e, beta_e C_tl, beta_e C_d w sqrt(2/rho))",
               "theta_hat_i [SI]")
    return files


# ---- driver -------------------------------------------------------------------------------------


def _episode_record(env_id: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Return the ``info["episode"]`` record of seed :data:`SEED` (what the run used: plant, payload)."""
    from ehagym.evaluation.runner import make_env

    env = make_env(env_id, env_kwargs)
    try:
        _, info = env.reset(seed=SEED)
    finally:
        env.close()
    rec = info.get("episode", {})
    return dict(rec) if isinstance(rec, Mapping) else {}



def reproduce(
    out: str | os.PathLike[str] = "results/reproduce",
    *,
    settings: Sequence[str] = ("ideal", "encoder8bit"),
    controllers: Sequence[str] | None = None,
    env_id: str = ENV_ID,
    base_env_kwargs: Mapping[str, Any] | None = None,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    controller_configs: Mapping[str, Mapping[str, Any]] | None = None,
    transient: float | None = None,
    figures: bool | Sequence[str] = True,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the reproduction and write its files to ``out``.

    Parameters
    ----------
    out : path
        Output folder.
    settings : sequence of str
        Sensor settings, keys of :data:`SETTINGS`.
    controllers : sequence of str
        Controllers to run: registered names or ``SCHEME:PATH`` specs (default ``CONTROLLERS``,
        with each setting's ``SETTING_EXTRA_CONTROLLERS``).
    env_id : str
        Environment (default :data:`ENV_ID`).
    base_env_kwargs : mapping, optional
        Env kwargs common to the settings (default :data:`BASE_ENV_KWARGS`).
    workers : int or None
        Local worker processes (``None``: one per CPU).
    backend : {"local", "ray"}
        Where the episodes run.
    ray_address : str or None
        Address of a Ray cluster.
    env_overrides : mapping, optional
        Env kwargs on top of the setting's (``--set env.key=value``).
    controller_configs : mapping, optional
        ``{controller: config}`` overrides.
    transient : float or None
        Metric transient [s] (default :data:`TRANSIENT`).
    figures : bool or sequence of str
        Draw the PNG figures (``True``: for every setting; a sequence: for those settings).
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        ``{"table2": Path, "markdown": Path, "table": dict, ...figure paths}``.

    Raises
    ------
    ValueError
        On an unknown setting (the valid ones are listed).
    """
    bad = [s for s in settings if s not in SETTINGS]
    if bad:
        raise ValueError(f"unknown setting(s) {bad}; valid settings are {list(SETTINGS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    transient = TRANSIENT if transient is None else float(transient)
    t0 = time.perf_counter()
    tables: dict[str, Any] = {}
    files: dict[str, Any] = {}
    env_kwargs_all: dict[str, Any] = {}
    sources: dict[str, dict[str, str]] = {}
    with executors.open_executor(workers, backend, ray_address) as ex:  # one pool for every setting
        for setting in settings:
            _reproduce_setting(setting, ex, out, controllers, env_id, base_env_kwargs, env_overrides,
                               controller_configs, transient, figures, progress, tables, files,
                               env_kwargs_all, sources)
    wall = time.perf_counter() - t0
    meta = {"env_id": env_id, "payload": _episode_record(env_id, env_kwargs_all[settings[0]]).get(
                "plant", {}).get("m_payload"),
            "episode_length": env_kwargs_all[settings[0]].get("episode_length"), "transient": transient}
    doc = {
        "setting": tables,
        "configs": sources,
        "meta": {**meta, "seed": SEED, "env_kwargs": env_kwargs_all, "wall_time_s": wall,
                 "units": {k: METRICS[m].display_unit for k, (m, _) in TABLE2_KEYS.items()},
                 "paper_table2": PAPER_TABLE2},
    }
    atomic_write_text(out / "table2.json", json.dumps(doc, indent=1, allow_nan=False))
    atomic_write_text(out / "table2.md", markdown(tables, meta))
    return {"table2": out / "table2.json", "markdown": out / "table2.md", "table": doc, **files}


def _reproduce_setting(setting: str, ex: executors.Executor, out: Path, controllers: Sequence[str] | None,
                       env_id: str,
                       base_env_kwargs: Mapping[str, Any] | None, env_overrides: Mapping[str, Any] | None,
                       controller_configs: Mapping[str, Mapping[str, Any]] | None, transient: float,
                       figures: bool | Sequence[str], progress: bool, tables: dict[str, Any],
                       files: dict[str, Any], env_kwargs_all: dict[str, Any],
                       sources: dict[str, dict[str, str]]) -> None:
    """One setting of :func:`reproduce` on the command's executor: its table, summary and figures."""
    base = BASE_ENV_KWARGS if base_env_kwargs is None else base_env_kwargs
    env_kwargs = {**base, **SETTINGS[setting], **dict(env_overrides or {})}
    env_kwargs_all[setting] = env_kwargs
    default = default_controllers()
    names = list(default if controllers is None else controllers)
    if tuple(names) == default:
        names += [c for c in setting_extra_controllers().get(setting, ()) if c not in names]
    cfgs, sources[setting] = setting_configs(setting, names, controller_configs)
    res = evaluate(names, env_id, [SEED], env_kwargs=env_kwargs,
                   controller_configs=cfgs, transient=transient, record=True, progress=progress,
                   executor=ex)
    tables[setting] = table2(res)
    atomic_write_text(out / f"summary_{setting}.json", json.dumps(res.to_dict(), indent=1))
    if figures is True or (not isinstance(figures, bool) and setting in figures):
        for k, p in draw_figures(res, out / "figures" / setting).items():
            files[f"{setting}_{k}"] = p
