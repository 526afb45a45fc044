"""The package's layering rule, checked on its import graph (every import statement, lazy ones too).

Layers, lowest first: errors/paths <- schema <- physics <- toolchain <- runtime <- mission | verify | hil <-
studies <- cli. A module may import its own subpackage and any lower layer; the three subpackages
of one layer do not import each other. No import cycles; no module imports another's private names.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "plumecosim"

LAYERS: list[tuple[str, ...]] = [
    ("plumecosim", "plumecosim.errors", "plumecosim.paths"),
    ("plumecosim.schema",),
    ("plumecosim.physics",),
    ("plumecosim.toolchain",),
    ("plumecosim.runtime",),
    ("plumecosim.mission", "plumecosim.verify", "plumecosim.hil"),
    ("plumecosim.studies",),
    ("plumecosim.cli",),
    ("plumecosim.__main__",),
]


def _group(module: str, layers: list[tuple[str, ...]]) -> tuple[int, str]:
    """(layer index, group) of ``module``: the longest group name it equals or lies under."""
    best = None
    for index, groups in enumerate(layers):
        for group in groups:
            if (module == group or module.startswith(group + ".")) and (
                best is None or len(group) > len(best[1])
            ):
                best = (index, group)
    if best is None:
        raise ValueError(f"{module}: in no layer")
    return best


def layering_violations(graph: dict[str, set[str]], layers: list[tuple[str, ...]] = LAYERS) -> list[str]:
    """Every edge ``a -> b`` of the import graph that breaks the layering rule."""
    problems = []
    for source, targets in sorted(graph.items()):
        layer, group = _group(source, layers)
        for target in sorted(targets):
            t_layer, t_group = _group(target, layers)
            if t_group == group or t_layer < layer or t_group == "plumecosim":
                continue
            problems.append(f"{source} imports {target}: layer {t_group} is not below {group}")
    return problems


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Cycles of the import graph (each once, as a path that returns to its start)."""
    cycles, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = "open"
        for target in sorted(graph.get(node, ())):
            if state.get(target) == "open":
                cycles.append(path[path.index(target) :] + [target] if target in path else [node, target])
            elif target not in state:
                visit(target, [*path, target])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def package_imports() -> tuple[dict[str, set[str]], list[str]]:
    """The package's import graph (module -> imported plumecosim modules) and every import of a
    private name (``_x``) from another module."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    private = []
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(module, path.name == "__init__.py", node)
                names = []
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    names.append(full if full in modules else base)
                    if alias.name.startswith("_") and not alias.name.startswith("__") and base != module:
                        private.append(f"{module} imports {base}.{alias.name}")
            else:
                continue
            graph[module].update(n for n in names if n in modules and n != module)
    return graph, private


def test_package_keeps_its_layers() -> None:
    graph, _ = package_imports()
    assert len(graph) > 40  # the walk found the package
    assert layering_violations(graph) == []


def test_no_import_cycles() -> None:
    graph, _ = package_imports()
    assert import_cycles(graph) == []


def test_no_module_imports_another_modules_private_names() -> None:
    _, private = package_imports()
    assert private == []


def test_the_call_order_is_one_module_both_loops_import() -> None:
    """The schedule (the master's call order as data) imports nothing of the package; the master's
    Python loop and its C step's driver both take the order from it."""
    graph, _ = package_imports()
    assert graph["plumecosim.runtime.schedule"] == set()
    assert {"plumecosim.runtime.master", "plumecosim.runtime.stepper"} <= {
        module for module, targets in graph.items() if "plumecosim.runtime.schedule" in targets
    }


@pytest.mark.parametrize(
    ("edge", "why"),
    [
        (
            ("plumecosim.runtime.master", "plumecosim.mission.scenario"),
            "layer plumecosim.mission is not below",
        ),
        (("plumecosim.physics.usv", "plumecosim.toolchain.build"), "layer plumecosim.toolchain is not below"),
        (("plumecosim.verify.run", "plumecosim.mission.metrics"), "layer plumecosim.mission is not below"),
        (("plumecosim.studies.summary", "plumecosim.cli"), "layer plumecosim.cli is not below"),
    ],
)
def test_the_rule_fails_on_a_bad_import(edge: tuple[str, str], why: str) -> None:
    """A synthetic graph: the real one plus one import that goes up (or sideways) a layer."""
    graph, _ = package_imports()
    graph[edge[0]] = graph[edge[0]] | {edge[1]}
    problems = layering_violations(graph)
    assert (
        len(problems) == 1 and why in problems[0] and problems[0].startswith(f"{edge[0]} imports {edge[1]}")
    )


def test_the_cycle_check_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert import_cycles(graph) == [["a", "b", "c", "a"]]


def test_public_api_resolves_and_import_is_light() -> None:
    """``import plumecosim`` loads no subpackage; each name of ``__all__`` resolves on first use."""
    import subprocess
    import sys

    probe = "import sys, plumecosim; print(sorted(m for m in sys.modules if m.startswith('plumecosim.')))"
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]"
    import plumecosim

    assert {"load_system", "FixedStepMaster", "RunResult", "run_scenario", "run_verify"} <= set(
        plumecosim.__all__
    )
    for name in plumecosim.__all__:
        assert getattr(plumecosim, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        plumecosim.nothing  # noqa: B018
