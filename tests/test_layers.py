"""The layering, read from the source with ``ast``: a one-way core, no hidden cycles.

Core (bottom to top): envs, agent, checkpoint, attacks, result, reference, evaluation,
data, algos, defenses, with the small shared modules errors, seeding, options and
adapters. Above it:
zoo, api, scan, results, radius, reproduce, fix, assertions, strategies, report, plots;
on top the CLI and the pytest plugin. Names are resolved to agent objects up there.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "robustcheck"
CORE = {
    "envs", "agent", "checkpoint", "attacks", "evaluation", "data", "algos", "defenses",
    "errors", "seeding", "options", "adapters", "agents", "safepickle", "observe", "mlp",
    "result", "reference",
    "certify", "cache", "paths",
}  # fmt: skip
UPPER = {
    "zoo", "api", "scan", "results", "radius", "reproduce", "fix", "assertions",
    "strategies", "report", "plots", "cli", "distributed",
}  # fmt: skip
LAZY_OK = {"gymnasium", "gymnasium_robotics", "mujoco", "minari", "h5py", "stable_baselines3"}
"""Third-party modules a core function may import when first used: heavy (MuJoCo and the
env registry cost seconds at import) or optional (stable-baselines3)."""


def modules() -> dict[str, Path]:
    """``robustcheck.x.y`` → file, for every module of the package."""
    out = {}
    for f in PKG.rglob("*.py"):
        parts = f.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def layer(module: str) -> str:
    """The top-level part of a ``robustcheck.*`` module name (``robustcheck.algos.ddpg`` →
    ``algos``); the package itself is ``robustcheck``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "robustcheck"


def imports(path: Path, module: str) -> list[tuple[str, bool, int]]:
    """``(imported module, inside a function, line)`` for every import of ``path``
    outside ``if TYPE_CHECKING:`` blocks; relative imports resolved against ``module``."""
    tree = ast.parse(path.read_text())
    type_only = {
        id(n)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
        for n in ast.walk(block)
    }
    in_function = {
        id(n)
        for fn in ast.walk(tree)
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
        for n in ast.walk(fn)
    }
    out = []
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = module.split(".")
                is_pkg = path.name == "__init__.py"
                pkg = pkg[: len(pkg) - node.level + (1 if is_pkg else 0)]
                base = ".".join([*pkg, base] if base else pkg)
            names = [base]
            # `from robustcheck.attacks import kinds` may name a submodule
            names += [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            out.append((name, id(node) in in_function, node.lineno))
    return out


MODULES = modules()


def internal(name: str) -> str | None:
    """The robustcheck module an import names (``None`` for third-party)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer(m) in CORE))
def test_core_never_imports_the_upper_layers(module):
    bad = [
        f"line {line}: {name}"
        for name, _, line in imports(MODULES[module], module)
        if (target := internal(name)) and (layer(target) in UPPER or "pytest_robustcheck" in name)
    ]
    assert not bad, f"{module} imports the upper layers: {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer(m) in CORE))
def test_core_hides_no_imports_inside_functions(module):
    bad = [
        f"line {line}: {name}"
        for name, lazy, line in imports(MODULES[module], module)
        if lazy and name.split(".")[0] not in LAZY_OK
    ]
    assert not bad, f"{module} imports inside functions: {bad}"


def test_the_import_graph_has_no_cycles():
    graph = {
        m: {t for name, _, _ in imports(f, m) if (t := internal(name)) and t != m}
        for m, f in MODULES.items()
    }
    for m in graph:
        # a package's __init__ re-exporting its submodules is not a cycle through them
        graph[m] = {t for t in graph[m] if not (m.startswith(t + ".") and t != "robustcheck")}
        graph[m].discard("robustcheck")  # the package root is lazy (importlib), never a cycle
    for m in list(graph):
        # importing a.b.c runs a.b's __init__ first: an edge to every module imported
        # runs that package's imports too
        for t in list(graph[m]):
            pkg = t.rpartition(".")[0]
            if pkg not in ("", "robustcheck") and pkg in MODULES and not m.startswith(pkg):
                graph[m].add(pkg)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                cycle = [*stack[stack.index(t) :], t]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_violation(tmp_path):
    """The parser behind these tests finds an import hidden in a function."""
    f = tmp_path / "mod.py"
    f.write_text("def f():\n    from robustcheck.zoo import Zoo\n")
    assert ("robustcheck.zoo", True, 2) in imports(f, "robustcheck.envs")
