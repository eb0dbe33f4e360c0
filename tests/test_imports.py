"""The package's architecture: the import-linter contracts in ``pyproject.toml`` hold, and no modules import
each other in a cycle.

grimp (import-linter's graph) reads every import statement, so imports inside functions count.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"

# Packages under mmnet/data/ that every dataset may use, so they are not in the "datasets" contract.
SHARED_DATA_PACKAGES = {"synth"}


def _contract(contract_id: str) -> dict:
    contracts = tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]["contracts"]
    return next(c for c in contracts if c.get("id") == contract_id)


def _subpackages(folder: Path, prefix: str) -> set[str]:
    return {f"{prefix}.{p.parent.name}" for p in folder.glob("*/__init__.py")}


def test_import_contracts_hold():
    lint_imports = Path(sys.executable).parent / "lint-imports"
    assert lint_imports.exists(), f"{lint_imports} is missing: pip install -e '.[dev]'"
    result = subprocess.run(
        [str(lint_imports), "--no-cache", "--no-logo", str(PYPROJECT)],
        cwd=ROOT,
        env={**os.environ, "COLUMNS": "200", "NO_COLOR": "1"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    if result.returncode != 0:
        pytest.fail(f"lint-imports failed:\n{result.stdout}\n{result.stderr}", pytrace=False)


def test_contracts_name_every_dataset_and_task_family():
    datasets = _subpackages(ROOT / "mmnet" / "data", "mmnet.data") - {
        f"mmnet.data.{name}" for name in SHARED_DATA_PACKAGES
    }
    assert set(_contract("datasets")["modules"]) == datasets, (
        "add each dataset package to the 'datasets' contract in pyproject.toml "
        "(or a shared one to SHARED_DATA_PACKAGES here)"
    )
    families = _subpackages(ROOT / "mmnet" / "tasks", "mmnet.tasks")
    assert set(_contract("task-families")["modules"]) == families, (
        "add each task family to the 'task-families' contract in pyproject.toml"
    )


def _strongly_connected_components(graph: grimp.ImportGraph) -> list[set[str]]:
    """Tarjan's algorithm, iterative; only the components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    successors = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in graph.modules}
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(successors[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(successors[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(component)
    return components


def _describe_cycles(graph: grimp.ImportGraph, component: set[str]) -> str:
    """The component's members and, for each of the first member's imports inside it, the shortest cycle."""
    start = min(component)
    described = [f"cycle among {', '.join(sorted(component))}:"]
    for following in sorted(m for m in graph.find_modules_directly_imported_by(start) if m in component):
        cycle = (start, *graph.find_shortest_chain(following, start))
        for importer, imported in zip(cycle, cycle[1:], strict=False):
            details = graph.get_import_details(importer=importer, imported=imported)
            lines = ", ".join(f"l.{d['line_number']}" for d in details)
            described.append(f"  {importer} -> {imported} ({lines})")
        described.append("")
    return "\n".join(described)


def test_no_module_import_cycles():
    # The acyclic_siblings contract catches cycles between sibling packages and modules, but not one between a
    # package's __init__ and a module inside it; this looks at every module.
    graph = grimp.build_graph("mmnet", cache_dir=None)
    cycles = [_describe_cycles(graph, c) for c in _strongly_connected_components(graph)]
    if cycles:
        pytest.fail("import cycles in mmnet:\n" + "\n".join(cycles), pytrace=False)
