"""The harness stays in parts: a short runner, short functions, one episode loop."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "ehagym" / "evaluation"


def _code_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of a function without its docstring."""
    n = fn.end_lineno - fn.lineno + 1
    first = fn.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        if isinstance(first.value.value, str):
            n -= first.end_lineno - first.lineno + 1
    return n


def _harness_files() -> list[Path]:
    """The harness's modules, its subpackages' included."""
    return sorted(HARNESS.rglob("*.py"))


def test_runner_is_short():
    assert len((HARNESS / "runner.py").read_text(encoding="utf-8").splitlines()) < 400


def test_no_module_above_900_lines():
    """A module of the packages stays under 900 lines (split by job)."""
    sizes = {p.relative_to(ROOT).as_posix(): len(p.read_text(encoding="utf-8").splitlines())
             for d in ("ehagym", "agents") for p in (ROOT / d).rglob("*.py")}
    long = sorted(f"{p} ({n} lines)" for p, n in sizes.items() if n > 900)
    assert not long, long


def test_each_part_of_the_tuning_package_is_short():
    """The parts of ``ehagym tune`` stay short (the protocol, a command of stages: the 80-line rule)."""
    parts = sorted(p for p in (HARNESS / "tuning").glob("*.py") if p.name != "protocol.py")
    assert len(parts) >= 6
    long = [f"{p.name} ({n} lines)" for p in parts
            if (n := len(p.read_text(encoding="utf-8").splitlines())) >= 400]
    assert not long, long


def test_no_harness_function_above_80_lines():
    long = []
    for path in _harness_files():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _code_lines(node) > 80:
                where = f"{path.relative_to(HARNESS)}:{node.lineno}"
                long.append(f"{where} {node.name} ({_code_lines(node)} lines)")
    assert not long, long


def test_one_episode_loop_in_the_harness():
    # env.step is called by the episode loop only (and by nothing else of the harness)
    callers = []
    for path in _harness_files():
        if ".step(" in path.read_text(encoding="utf-8"):
            callers.append(path.relative_to(HARNESS).as_posix())
    assert callers == ["episode.py"], callers


# ---- one episode loop and one metrics module across the package, the benchmarks and the tests ----
#: Files that call ``.step(`` besides the episode loop, and why (none computes a metric).
STEP_CALLERS = {
    "ehagym/evaluation/episode.py": "the episode loop",
    "agents/residual/wrapper.py": "the training wrapper's own step (a Gymnasium wrapper)",
    "agents/residual/vec.py": "the residual VecEnv's own step (an SB3 VecEnv on the vector env)",
    "agents/bench.py": "controller and residual-VecEnv timings",
    "ehagym/bench.py": "the speed suite's env and vector-env timings",
    "benchmarks/accuracy.py": "integrator accuracy of the plant step",
    "benchmarks/envs.py": "env step timings",
    "benchmarks/compare_in_process.py": "env step timings of two revisions in one process",
    "benchmarks/profile_env.py": "env step profile",
    "benchmarks/vector_ratio.py": "vector env step timings",
    "benchmarks/residual_bench.py": "the base's training return (residual VecEnv, a = 0) for the seed figure",
    "tests/episode_fixture.py": "pins the env's episodes and rewards bit for bit (no controller)",
    "tests/test_controllers.py": "env-API check: every controller's actions on both envs",
    "tests/test_residual_rows.py": "rows of one residual controller against one controller per env",
    "tests/test_envs.py": "env-API checks",
    "tests/test_fast_path.py": "numba and numpy paths step for step",
    "tests/test_kernels.py": "compiled and NUMBA_DISABLE_JIT trajectories step for step",
    "tests/test_effect_stages.py": "effect stages against the plain env driven by the transformed commands",
    "tests/test_laws_compiled.py": "compiled laws against the reference laws step for step",
    "tests/test_residual_vec.py": "batched residual VecEnv against a DummyVecEnv step for step",
    "tests/test_residual.py": "training wrapper checks",
    "tests/test_new_law.py": "a residual wrapper on a newly registered law against the law alone",
    "tests/test_residual_bench.py": "the TV(u) reward term against the wrapper's applied commands",
    "tests/test_robustness.py": "start-up bound checks and the recorded commands of the *_plain laws",
    "tests/test_sensors.py": "sensor models step for step",
    "tests/test_spec.py": "spec against keyword arguments, step for step",
    "tests/test_vector.py": "vector env against single envs",
    "tests/test_layout.py": "this check (the string)",
}
#: Formulas of the metrics (sigma_e: ``ddof=1``; TV(u): ``abs(diff(...))``; RMS: ``sqrt(mean(x**2))``).
METRIC_FORMULAS = re.compile(
    r"ddof\s*=\s*1|np\.abs\(np\.diff\(|np\.sqrt\(np\.mean\(|np\.sqrt\(\(\w+\s*\*\*\s*2\)"
)
#: Where the formulas may stand: the metrics module, and the tests that check it against them.
FORMULA_FILES = {"ehagym/evaluation/metrics.py", "tests/test_evaluation.py", "tests/test_layout.py"}
#: The one formula the statistics may write, and how often: a metric's sample std over episodes.
STATS_FORMULAS = ("ehagym/evaluation/stats.py", ["ddof=1"])


def _sources() -> list[Path]:
    dirs = [ROOT / "ehagym", ROOT / "agents", ROOT / "benchmarks", ROOT / "tests"]
    return sorted(p for d in dirs for p in d.rglob("*.py")
                  if ".venv" not in p.parts)


def _rel(p: Path) -> str:
    return p.relative_to(ROOT).as_posix()


def test_only_named_files_step_an_env():
    """``.step(`` outside the envs and the physics: the episode loop, or a named env/timing check."""
    callers = {_rel(p) for p in _sources() if ".step(" in p.read_text(encoding="utf-8")
               and not _rel(p).startswith(("ehagym/envs/", "ehagym/physics/"))}
    assert callers <= set(STEP_CALLERS), sorted(callers - set(STEP_CALLERS))


def test_the_formula_pattern_finds_a_rollout_of_its_own():
    """The rule below sees the formulas of a hand-written rollout."""
    for line in ("sel.std(0, ddof=1)", "np.abs(np.diff(u, axis=0)).sum(0)", "np.sqrt((w ** 2).mean(0))",
                 "np.sqrt(np.mean(e ** 2))"):
        assert METRIC_FORMULAS.search(line), line


def test_metrics_are_computed_in_the_metrics_module_only():
    """No other file computes sigma_e, TV(u) or an RMS error: they come from ehagym.evaluation.metrics.

    The statistics (:func:`ehagym.evaluation.stats.summarize_values`) take the sample std of a
    metric over episodes, once.
    """
    found = {_rel(p): [m.group(0) for m in METRIC_FORMULAS.finditer(p.read_text(encoding="utf-8"))]
             for p in _sources() if _rel(p) not in FORMULA_FILES}
    stats, allowed = STATS_FORMULAS
    assert found.pop(stats) == allowed
    bad = [f"{rel}: {m}" for rel, ms in found.items() for m in ms]
    assert not bad, bad


def _imports(text: str) -> set[str]:
    """Top-level names of the modules a source imports."""
    out = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module.split(".")[0])
    return out


def test_tests_and_benchmarks_do_not_import_each_other():
    """Shared cases live in the package (ehagym.evaluation.cases) or a tests/ helper, not the other folder."""
    mods = {d: {p.stem for p in (ROOT / d).glob("*.py")} | {d} for d in ("tests", "benchmarks")}
    bad = []
    for p in _sources():
        rel, text = _rel(p), p.read_text(encoding="utf-8")
        for mine, other in (("benchmarks", "tests"), ("tests", "benchmarks")):
            if rel.startswith(mine + "/"):
                own = {q.stem for q in (ROOT / mine).glob("*.py")}
                hit = (_imports(text) - own) & mods[other]
                if hit or re.search(rf"""sys\.path\.insert\([^)]*["']{other}["']""", text):
                    bad.append(f"{rel}: {sorted(hit) or other}")
    assert not bad, bad


# ---- one seed registry and one disjointness check -----------------------------------------------
SEEDS = "ehagym/evaluation/seeds.py"
#: The registry's checks: every other seed check calls one of them (or a seed check that does).
SEED_CHECKS = {"check_disjoint", "check_unregistered"}


def _seed_checks(tree: ast.AST) -> dict[str, set[str]]:
    """``{name: names it calls}`` of the functions that check seeds by their name."""
    out = {}
    for f in ast.walk(tree):
        if isinstance(f, ast.FunctionDef) and ("disjoint" in f.name or (f.name.startswith("check")
                                                                         and "seed" in f.name)):
            out[f.name] = {c.func.id if isinstance(c.func, ast.Name) else getattr(c.func, "attr", "")
                           for c in ast.walk(f) if isinstance(c, ast.Call)}
    return out


def _bypassing(checks: dict[str, set[str]]) -> list[str]:
    """Seed checks that reach none of :data:`SEED_CHECKS`, directly or through another seed check."""
    reach = set(SEED_CHECKS)
    while True:
        more = {n for n, called in checks.items() if called & reach} - reach
        if not more:
            return sorted(set(checks) - reach)
        reach |= more


def test_every_seed_check_goes_through_the_registry_check():
    """The registry is defined in seeds.py only, and every seed check elsewhere ends in its check."""
    defined, checks = [], {}
    for p in _sources():
        rel, tree = _rel(p), ast.parse(p.read_text(encoding="utf-8"))
        if rel == SEEDS or rel.startswith("tests/"):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign | ast.AnnAssign):
                names = node.targets if isinstance(node, ast.Assign) else [node.target]
                if any(isinstance(t, ast.Name) and t.id == "EVALUATION_SEEDS" for t in names):
                    defined.append(rel)
        checks |= {f"{rel}:{n}": c for n, c in _seed_checks(tree).items()}
    plain = {k.rpartition(":")[2]: c for k, c in checks.items()}
    assert checks and not defined, defined
    assert not (SEED_CHECKS & set(plain)), "the registry's checks are defined in seeds.py only"
    assert not _bypassing(plain), _bypassing(plain)


def test_the_seed_check_rule_sees_a_check_of_its_own():
    """The rule above flags a seed check that compares sets itself, and one that calls only it."""
    src = ("def check_my_seeds(a, b):\n    if set(a) & set(b):\n        raise ValueError\n"
           "def check_bench_seeds(a):\n    check_my_seeds(a, [0])\n"
           "def check_train_seeds(a):\n    check_disjoint(a=a, b=[0])\n")
    assert _bypassing(_seed_checks(ast.parse(src))) == ["check_bench_seeds", "check_my_seeds"]


# ---- torch and stable-baselines3 only under agents/residual/, and at import only by its SB3 VecEnv ----
#: The modules that import torch or stable-baselines3 when they are imported (not only inside a
#: function), and why; every other module of the package imports them where it needs them.
RL_AT_IMPORT = {"agents/residual/vec.py": "ResidualVecEnv subclasses SB3's VecEnv"}
RL_MODULES = ("torch", "stable_baselines3", "agents.residual.vec")


def _rl_imports(tree: ast.AST, module_level: bool) -> set[str]:
    """The RL modules a tree imports: all of them, or only those imported when the module is."""
    out: set[str] = set()
    nodes = list(ast.iter_child_nodes(tree))
    while nodes:
        node = nodes.pop()
        if module_level and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module]
        else:
            names = []
        out |= {m for m in RL_MODULES for n in names if n == m or n.startswith(m + ".")}
        nodes.extend(ast.iter_child_nodes(node))
    return out


def test_torch_and_sb3_are_imported_only_under_agents_residual():
    bad = []
    for p in _sources():
        rel = _rel(p)
        if rel.startswith("tests/"):
            continue
        tree = ast.parse(p.read_text(encoding="utf-8"))
        anywhere = _rl_imports(tree, module_level=False) - {"agents.residual.vec"}
        if anywhere and not rel.startswith("agents/residual/"):
            bad.append(f"{rel} imports {sorted(anywhere)}")
        at_import = _rl_imports(tree, module_level=True)
        if at_import and rel not in RL_AT_IMPORT:
            bad.append(f"{rel} imports {sorted(at_import)} when it is imported")
    assert not bad, bad


def test_the_rl_import_rule_sees_module_level_and_nested_imports():
    text = ("import torch\nif X:\n    from stable_baselines3.common import vec_env\n"
            "def f():\n    import torch\n")
    assert _rl_imports(ast.parse(text), module_level=True) == {"torch", "stable_baselines3"}
    lazy = ast.parse("def f():\n    from agents.residual.vec import make_vec_env\n")
    assert _rl_imports(lazy, module_level=True) == set()
    assert _rl_imports(lazy, module_level=False) == {"agents.residual.vec"}


# ---- the physics layer: imports nothing above it; the compiled kernels know arrays only ----------
PHYSICS = ROOT / "ehagym" / "physics"
#: The compiled-kernel modules: plain arrays in and out, no parameter classes.
KERNEL_MODULES = {"jit", "integrate", "eha_kernels", "arm_kernels", "array_kernels", "effect_kernels",
                  "arm_fx_kernels", "arm_equations"}


def _absolute_imports(text: str) -> set[str]:
    """Full dotted names of the modules a source imports (function-local and TYPE_CHECKING too)."""
    out = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_physics_imports_nothing_above_it():
    """ehagym.physics reads only itself and the shipped configs (never envs, scenario, spec, ...)."""
    allowed = ("ehagym.physics", "ehagym.configs")
    bad = [f"{p.name}: {m}" for p in sorted(PHYSICS.glob("*.py"))
           for m in sorted(_absolute_imports(p.read_text(encoding="utf-8")))
           if m.split(".")[0] in ("ehagym", "agents") and m != "ehagym" and not m.startswith(allowed)]
    assert not bad, bad


def test_kernel_modules_import_only_kernel_modules():
    """The compiled kernels import no parameter class: the packers live beside the classes they read."""
    assert KERNEL_MODULES <= {p.stem for p in PHYSICS.glob("*.py")}
    ok = tuple(f"ehagym.physics.{k}" for k in KERNEL_MODULES)
    bad = [f"{name}.py: {m}" for name in sorted(KERNEL_MODULES)
           for m in sorted(_absolute_imports((PHYSICS / f"{name}.py").read_text(encoding="utf-8")))
           if m.split(".")[0] == "ehagym" and m not in ("ehagym", "ehagym.physics")
           and not any(m == k or m.startswith(k + ".") for k in ok)]
    assert not bad, bad


def test_physics_modules_are_short():
    long = [f"{p.name} ({n} lines)" for p in sorted(PHYSICS.glob("*.py"))
            if (n := len(p.read_text(encoding="utf-8").splitlines())) >= 600]
    assert not long, long
