"""The import graphs have no cycles: Python modules of htssac, and Rust modules of knnmi
through ``use``/``crate::`` paths (DEVELOPERS: architecture you can see)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "python" / "htssac"
CRATE = ROOT / "crates" / "knnmi" / "src"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def python_import_graph() -> dict[str, set[str]]:
    """Module → the htssac modules it imports (at any depth of the file; a package's
    ``__init__`` counts as itself, so ``from htssac import x`` is an edge to ``htssac``
    unless ``x`` is a module)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]  # fmt: skip
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
    return graph


def rust_use_graph() -> dict[str, set[str]]:
    """Module → the crate modules it names through ``crate::<module>`` (lib.rs left out:
    it only declares and re-exports)."""
    modules = {p.stem for p in CRATE.glob("*.rs")} - {"lib", "main"}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for m in modules:
        text = (CRATE / f"{m}.rs").read_text()
        text = text.split("#[cfg(test)]")[0]  # unit tests may reach anywhere
        for used in re.findall(r"crate::(\w+)", text):
            if used in modules and used != m:
                graph[m].add(used)
        for group in re.findall(r"crate::\{([^}]*)\}", text):
            for used in re.findall(r"\b(\w+)::", group) + re.findall(r"\b(\w+)\b", group):
                if used in modules and used != m:
                    graph[m].add(used)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_python_modules_import_without_cycles():
    graph = python_import_graph()
    assert "htssac.rollout" in graph["htssac.training.epochs"]  # the graph sees imports
    assert cycles(graph) == []


def test_rust_modules_use_each_other_without_cycles():
    graph = rust_use_graph()
    assert "strips" in graph["pair"]  # the graph sees uses
    assert cycles(graph) == []


LOWER_LAYERS = ("htssac.training", "htssac.agents", "htssac.envs", "htssac.rollout")
"""Packages and modules below the evaluation: evaluation runs them, never the reverse."""


def _in_layer(module: str, layer: str) -> bool:
    return module == layer or module.startswith(f"{layer}.")


def test_lower_layers_import_nothing_from_the_evaluation():
    graph = python_import_graph()
    for layer in LOWER_LAYERS:
        starts = [m for m in graph if _in_layer(m, layer)]
        assert starts, f"no module of {layer}"  # the layer is where the test looks
        reached, todo = set(starts), list(starts)
        while todo:  # every module reachable from the layer, at any depth
            for target in graph[todo.pop()] - reached:
                reached.add(target)
                todo.append(target)
        upward = sorted(m for m in reached if _in_layer(m, "htssac.evaluation"))
        assert upward == [], f"{layer} imports the evaluation: {upward}"


MAX_FUNCTION_LINES = 100
MAX_MODULE_LINES = 800


def test_no_function_over_100_lines_and_no_module_over_800():
    """Readable units (issue 45): a longer function is split into named steps, a longer
    module by role."""
    long_functions, long_modules = [], []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        name = _module_name(path)
        if len(text.splitlines()) > MAX_MODULE_LINES:
            long_modules.append(f"{name}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long_functions.append(f"{name}.{node.name}: {lines} lines")
    assert not long_functions, long_functions
    assert not long_modules, long_modules


def test_the_experiment_machinery_is_one_subpackage_above_training():
    """Campaigns, sweeps, stores and reports live in htssac.experiments; training and
    evaluation never import them, and they never import the pipeline (which reports with
    them): the layers point down."""
    graph = python_import_graph()
    lower = ("htssac.training", "htssac.evaluation", "htssac.envs", "htssac.agents",
             "htssac.knnmi", "htssac.rollout")  # fmt: skip
    upward = sorted(
        f"{module} -> {target}"
        for module, targets in graph.items()
        if module.startswith(lower)
        for target in targets
        if target.startswith("htssac.experiments")
    )
    upward += sorted(
        f"{module} -> htssac.pipeline"
        for module, targets in graph.items()
        if module.startswith("htssac.experiments") and "htssac.pipeline" in targets
    )
    assert not upward, upward
    assert not (PACKAGE / "report.py").exists() and (PACKAGE / "experiments" / "report").is_dir()
