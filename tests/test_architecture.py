"""The house's rules, checked on the code itself: layering, module sizes, no tool calling another's main."""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("architecture", ROOT / "scripts" / "architecture.py")
arch = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(arch)

MODULES = sorted(p for pkg in ("sysid", "learned") for p in (ROOT / pkg).rglob("*.py"))


def test_layering_holds():
    """Every import between parts is one that scripts/architecture.py's ALLOWED table permits."""
    assert arch.violations() == []


def test_sysid_never_imports_learned():
    graph = arch.module_graph()
    bad = [(a, b) for a, bs in graph.items() if a.startswith("sysid") for b in bs if b.startswith("learned")]
    assert bad == []


def test_violations_are_reported():
    """The check can fail: a model module importing the simulator is flagged."""
    graph = arch.module_graph()
    graph["sysid.model.params"] = graph["sysid.model.params"] | {"sysid.control.shooting"}
    assert any("sysid.model.params imports sysid.control.shooting" in v for v in arch.violations(graph))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_module_size_or_reason(path):
    """No module over 600 lines unless its docstring says why ("over 600 lines because ...")."""
    text = path.read_text(encoding="utf-8")
    n = text.count("\n")
    if n <= 600:
        return
    doc = ast.get_docstring(ast.parse(text)) or ""
    assert re.search(r"over 600 lines", doc), f"{path.relative_to(ROOT)}: {n} lines and no stated reason"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_calls_another_tools_main(path):
    """``x.main(...)`` / ``cli_main(...)`` of another command is never called from library code."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
             and n.func.attr in ("main", "cli_main")]
    assert calls == [], f"{path.relative_to(ROOT)} calls {[ast.unparse(c.func) for c in calls]}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_docstrings_do_not_narrate_history(path):
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    assert not re.search(r"\bissue \d+", doc, re.I), f"{path.relative_to(ROOT)}: module docstring cites an issue"


def test_architecture_doc_lists_every_module_and_part():
    """docs/architecture.md's module table is current (regenerate: python scripts/architecture.py --doc ...)."""
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    begin, end = doc.index(arch.TABLE_BEGIN), doc.index(arch.TABLE_END)
    assert doc[begin + len(arch.TABLE_BEGIN):end].strip() == arch.module_table()
    assert (ROOT / "docs" / "architecture.svg").is_file()
