"""The architecture contracts of docs/architecture.md that import-linter cannot state.

* No module imports another package's private modules (``pkg._x``) — only the names a
  package exports. Inside one package (the same top-level package and the same first
  sub-package) the private modules may use each other.
* No import cycle between modules at import time (imports inside functions and under
  ``TYPE_CHECKING`` do not run at import time and are not counted).
* The layer contracts themselves: ``lint-imports`` passes (it runs in ``.ci/run`` too; here
  so that a developer's ``pytest`` sees a broken layer at once).
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("labgyro", "drivers", "procedures", "sim_backend", "benchmarks")


def _modules() -> Iterator[tuple[str, Path]]:
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            yield ".".join(parts), path


def _owner(module: str) -> str:
    """The package whose privates a module may use: everything up to its first ``_x`` part."""
    parts = module.split(".")
    for i, part in enumerate(parts):
        if part.startswith("_") and part != "__main__":
            return ".".join(parts[:i])
    return module if module.count(".") == 0 else ".".join(parts[:-1]) or module


def _runtime_imports(tree: ast.Module) -> Iterator[tuple[int, str]]:
    """Module-level imports (not in functions, not under ``if TYPE_CHECKING``)."""

    def walk(nodes: list[ast.stmt]) -> Iterator[tuple[int, str]]:
        for node in nodes:
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield node.lineno, a.name
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                yield node.lineno, node.module
                for a in node.names:
                    yield node.lineno, f"{node.module}.{a.name}"
            elif isinstance(node, ast.If):
                test = ast.unparse(node.test)
                if "TYPE_CHECKING" not in test:
                    yield from walk(node.body)
                yield from walk(node.orelse)
            elif isinstance(node, ast.Try):
                yield from walk(node.body)
                for h in node.handlers:
                    yield from walk(h.body)
                yield from walk(node.orelse)
                yield from walk(node.finalbody)

    yield from walk(tree.body)


def _all_imports(tree: ast.Module) -> Iterator[tuple[int, str]]:
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module


def _private_target(name: str) -> str | None:
    """The private package prefix an imported dotted name reaches into, if any."""
    parts = name.split(".")
    if parts[0] not in PACKAGES:
        return None
    for i, part in enumerate(parts[1:], start=1):
        if part.startswith("_") and not part.startswith("__"):
            return ".".join(parts[:i])
    return None


def test_no_module_imports_another_packages_private_modules() -> None:
    bad: list[str] = []
    for module, path in _modules():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for lineno, name in _all_imports(tree):
            pkg = _private_target(name)
            if pkg is None:
                continue
            # allowed: the private module belongs to the importer's own package
            if module == pkg or module.startswith(pkg + "."):
                continue
            bad.append(f"{path.relative_to(ROOT)}:{lineno}: {name}")
    assert not bad, "imports of another package's private modules:\n" + "\n".join(bad)


def test_every_package_declares_its_public_names() -> None:
    missing = []
    for module, path in _modules():
        if path.name != "__init__.py" or module in ("benchmarks",):
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        has_all = any(
            isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "__all__" for t in n.targets)
            for n in tree.body
        )
        if not has_all and len(tree.body) > 1:
            missing.append(str(path.relative_to(ROOT)))
    assert not missing, "packages without __all__: " + ", ".join(missing)


def _module_of(name: str, known: set[str]) -> str | None:
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def test_no_import_cycle_at_import_time() -> None:
    paths = dict(_modules())
    known = set(paths)
    graph: dict[str, set[str]] = {m: set() for m in known}
    for module, path in paths.items():
        for _, name in _runtime_imports(ast.parse(path.read_text(encoding="utf-8"))):
            target = _module_of(name, known)
            if target and target != module and not module.startswith(target + "."):
                graph[module].add(target)
    # Tarjan's strongly connected components
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    sys.setrecursionlimit(10000)

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


@pytest.mark.skipif(shutil.which("lint-imports") is None, reason="import-linter not installed")
def test_import_linter_contracts_hold() -> None:
    proc = subprocess.run(
        [shutil.which("lint-imports") or "lint-imports", "--no-cache"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
