"""The house's shape, read off the sources (issue 19): data flows one way, small public APIs, short functions.

Every ``import`` statement is read from the syntax tree, including those inside functions (the lazy ones), so a
late import cannot run upward unnoticed.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("bricks", "solver", "fixators", "assembly", "firmware_cfg", "liquifab")
"""The packages from the bottom up: each may import only the ones before it (``solver`` none of them)."""
INDEPENDENT = {"solver": ()}
"""Packages that import fewer of the lower ones than their layer allows: ``solver`` is a generic CMC solver on
triangle meshes and knows no bricks."""
MAX_FUNCTION_LINES = 80
"""Issue 19: no function over about 80 lines in solver/, fixators/, assembly/, firmware_cfg/ (and the rest)."""
MAX_EXPORTS = 13
"""Issue 19: each package's ``__init__`` exports its public API only, "about 10 names"."""


def _sources(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


def _imported_packages(path: Path) -> set[str]:
    """Our top-level packages that ``path`` imports anywhere in it (relative imports stay in the package)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(LAYERS)


@pytest.mark.parametrize("package", LAYERS)
def test_no_package_imports_one_above_it(package):
    allowed = set(INDEPENDENT.get(package, LAYERS[: LAYERS.index(package)])) | {package}
    upward = {str(p.relative_to(ROOT)): sorted(_imported_packages(p) - allowed) for p in _sources(package)}
    assert not {k: v for k, v in upward.items() if v}, upward


def test_the_layer_check_sees_a_lazy_upward_import(tmp_path):
    """The check itself: an import inside a function counts."""
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from liquifab.cli import app\n    import fixators.build\n")
    assert _imported_packages(module) == {"liquifab", "fixators"}


def test_no_function_is_longer_than_about_80_lines():
    long = []
    for package in LAYERS:
        for path in _sources(package):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {lines} lines")
    assert not long, long


@pytest.mark.parametrize("package", LAYERS[:-1])
def test_each_package_exports_a_small_public_api_that_resolves(package):
    module = importlib.import_module(package)
    exported = list(module.__all__)
    assert 0 < len(exported) <= MAX_EXPORTS, (package, len(exported), exported)
    assert len(set(exported)) == len(exported)
    for name in exported:  # every exported name is there (the lazy ``__getattr__`` ones load on first use)
        assert getattr(module, name) is not None, (package, name)
