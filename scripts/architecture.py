"""The project's import structure: which part imports which, checked against the layering rules.

Reads every module of ``sysid`` and ``learned`` with :mod:`ast` (module-level and function-level
imports alike, relative imports resolved), maps each module to its *part* (a sub-package such as
``sysid.model``, or ``sysid.cli`` / ``learned.cli`` for the command modules at the top of each
package) and compares the part-to-part imports with :data:`ALLOWED`.

Usage::

    python scripts/architecture.py --check                 # exit 1 and list every forbidden import
    python scripts/architecture.py --figure docs/architecture.svg   # draw the part graph

The figure in ``docs/architecture.md`` is drawn by this script, so it shows the imports the code
has, not the ones someone remembers. ``tests/test_architecture.py`` runs the check.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sysid", "learned")

# The parts, in the order of the data flow (left to right in the figure), with a one-line role.
PARTS: dict[str, str] = {
    "sysid.core": "errors, CLI plumbing, the public API (sysid/__init__, _errors, _cli, _threads)",
    "sysid.model": "parameters, geometry, friction laws, profiles, the hybrid models",
    "sysid.solver": "RK steps, the event simulator, dense output, the scipy reference",
    "sysid.data": "the dataset format, loader, preprocessing, trial preparation",
    "sysid.synth": "the virtual rig (synthetic recordings)",
    "sysid.identify": "trial fit, regimes, actuator identification",
    "sysid.control": "sweeps, Levenberg-Marquardt, shooting, reachable set",
    "sysid.plotting": "figures",
    "sysid.cli": "python -m sysid.<command>",
    "learned.core": "Lightning plumbing, paths, the shared losses and physics loading",
    "learned.residual": "residual network, hybrid model, training, evaluation",
    "learned.inversion": "inverse model: data, network, training, comparison",
    "learned.deploy": "table format, firmware model, export, closed loop",
    "learned.orchestration": "stage engine, stages, settings, report",
    "learned.cli": "python -m learned.<command>",
}

# What each part may import (besides itself and third-party packages).
_SYSID_LIB = ["sysid.core", "sysid.model", "sysid.solver", "sysid.data", "sysid.synth", "sysid.identify",
              "sysid.control", "sysid.plotting"]
ALLOWED: dict[str, set[str]] = {
    "sysid.core": {"sysid.model", "sysid.solver"},      # the public API re-exports the physics core
    "sysid.model": {"sysid.core"},
    "sysid.solver": {"sysid.core", "sysid.model"},
    "sysid.data": {"sysid.core", "sysid.model", "sysid.solver"},
    "sysid.synth": {"sysid.core", "sysid.model", "sysid.solver", "sysid.data"},
    "sysid.identify": {"sysid.core", "sysid.model", "sysid.solver", "sysid.data", "sysid.plotting"},
    "sysid.control": {"sysid.core", "sysid.model", "sysid.solver", "sysid.plotting"},
    "sysid.plotting": {"sysid.core", "sysid.model", "sysid.solver", "sysid.data"},   # results by duck typing
    "sysid.cli": set(_SYSID_LIB),
    "learned.core": set(_SYSID_LIB),
    "learned.residual": set(_SYSID_LIB) | {"learned.core"},
    "learned.inversion": set(_SYSID_LIB) | {"learned.core", "learned.residual"},
    "learned.deploy": set(_SYSID_LIB) | {"learned.core", "learned.residual", "learned.inversion"},
    "learned.orchestration": set(_SYSID_LIB) | {"learned.core", "learned.residual", "learned.inversion",
                                                "learned.deploy"},
    "learned.cli": set(_SYSID_LIB) | {"sysid.cli", "learned.core", "learned.residual", "learned.inversion",
                                      "learned.deploy", "learned.orchestration"},
}


def module_name(path: Path) -> str:
    """Dotted module name of a file below :data:`ROOT` (``sysid/model/params.py`` -> ``sysid.model.params``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def part_of(module: str) -> str:
    """The part a module belongs to (see :data:`PARTS`)."""
    pieces = module.split(".")
    top = pieces[0]
    if len(pieces) == 1:
        return f"{top}.core"
    sub = f"{top}.{pieces[1]}"
    if sub in PARTS:
        return sub
    if pieces[1].startswith("_") or len(pieces) > 2 or module not in _commands():
        return f"{top}.core"                             # plumbing at the top of the package
    return f"{top}.cli"                                  # a command: `python -m <module>`


_COMMANDS: set[str] = set()


def _commands() -> set[str]:
    """The modules at the top of each package that run as ``python -m`` (they have a ``__main__`` block)."""
    if not _COMMANDS:
        for pkg in PACKAGES:
            for path in (ROOT / pkg).glob("*.py"):
                if 'if __name__ == "__main__"' in path.read_text(encoding="utf-8"):
                    _COMMANDS.add(module_name(path))
    return _COMMANDS


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _runtime_nodes(tree: ast.AST):
    """Every node of ``tree`` except those under ``if TYPE_CHECKING:`` (imports for annotations only)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def imports_of(path: Path) -> set[str]:
    """Absolute names of the project modules that ``path`` imports at run time (anywhere in the file)."""
    mod = module_name(path)
    package = mod if _is_package(path) else mod.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in _runtime_nodes(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            for alias in node.names:                     # `from sysid.model import params` imports a module
                found.add(f"{target}.{alias.name}")
    known = {module_name(p) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    out = set()
    for name in found:
        while name and name not in known:
            name = name.rpartition(".")[0]
        if name and name.split(".")[0] in PACKAGES and name != mod:
            out.add(name)
    return out


def module_graph() -> dict[str, set[str]]:
    """``{module: {imported project modules}}`` for every module of the project."""
    return {module_name(p): imports_of(p) for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def part_graph(graph: dict[str, set[str]] | None = None) -> dict[tuple[str, str], list[tuple[str, str]]]:
    """``{(part_a, part_b): [(module_a, module_b), ...]}`` for every import across two parts."""
    graph = module_graph() if graph is None else graph
    edges: dict[tuple[str, str], list[tuple[str, str]]] = defaultdict(list)
    for a, targets in graph.items():
        for b in sorted(targets):
            pa, pb = part_of(a), part_of(b)
            if pa != pb:
                edges[(pa, pb)].append((a, b))
    return dict(edges)


def violations(graph: dict[str, set[str]] | None = None) -> list[str]:
    """One line per import that :data:`ALLOWED` forbids (empty when the layering holds)."""
    out = []
    for (pa, pb), pairs in sorted(part_graph(graph).items()):
        if pa not in ALLOWED:
            out.extend(f"{a}: module of unknown part {pa}" for a, _ in pairs)
        elif pb not in ALLOWED[pa]:
            out.extend(f"{a} imports {b}: {pa} may not import {pb}" for a, b in pairs)
    return out


def draw(path: Path) -> None:
    """Draw the part graph: parts in data-flow columns, an arrow per part-to-part import."""
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["svg.fonttype"] = "none"          # text stays text in the SVG (small, diffable)
    matplotlib.rcParams["svg.hashsalt"] = "architecture"  # stable ids: the same imports give the same file
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyArrowPatch

    edges = part_graph()
    # columns follow the data flow; rows spread the parts of a column
    layout = {
        "sysid.core": (0, 2.0), "sysid.model": (1, 3.0), "sysid.solver": (2, 3.0), "sysid.data": (1, 1.0),
        "sysid.synth": (3, 4.2), "sysid.identify": (3, 1.0), "sysid.control": (3, 3.0),
        "sysid.plotting": (2, 1.6), "sysid.cli": (4, 4.6),
        "learned.core": (4, 0.2), "learned.residual": (5, 1.0), "learned.inversion": (5, 3.0),
        "learned.deploy": (6, 2.0), "learned.orchestration": (7, 2.0), "learned.cli": (8, 2.0),
    }
    fig = Figure(figsize=(15, 6.2))
    ax = fig.add_subplot(1, 1, 1)
    ax.set_axis_off()
    ax.set_xlim(-0.7, 8.7)
    ax.set_ylim(-0.4, 5.2)
    for name, (x, y) in layout.items():
        colour = "#dbe9f6" if name.startswith("sysid") else "#fde2c8"
        ax.text(x, y, name.replace("sysid.", "sysid\n.").replace("learned.", "learned\n."), ha="center",
                va="center", fontsize=8.5, zorder=3,
                bbox=dict(boxstyle="round,pad=0.35", fc=colour, ec="#555555"))
    for (pa, pb), pairs in sorted(edges.items()):
        if pa not in layout or pb not in layout or pb.endswith(".core"):
            continue                                     # every part may use the plumbing: not drawn
        bad = pa in ALLOWED and pb not in ALLOWED[pa]
        (xa, ya), (xb, yb) = layout[pa], layout[pb]
        ax.add_patch(FancyArrowPatch((xa, ya), (xb, yb), arrowstyle="-|>", mutation_scale=9,
                                     shrinkA=24, shrinkB=24, connectionstyle="arc3,rad=0.12",
                                     color="#c0392b" if bad else "#7f8c8d", lw=0.5 + 0.25 * min(len(pairs), 8),
                                     alpha=0.8, zorder=1))
    ax.set_title("catapult-sysid: imports between parts (arrow: importer -> imported; width: number of "
                 "module pairs; red: forbidden;\n imports of the plumbing parts sysid.core / learned.core are "
                 "not drawn). Drawn by scripts/architecture.py", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


TABLE_BEGIN = "<!-- module table: python scripts/architecture.py --doc docs/architecture.md -->"
TABLE_END = "<!-- end of module table -->"


def module_table() -> str:
    """A markdown table: per part, its role and its modules."""
    by_part: dict[str, list[str]] = defaultdict(list)
    for path in sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")):
        by_part[part_of(module_name(path))].append(f"`{path.relative_to(ROOT).as_posix()}`")
    rows = ["| part | role | modules |", "| --- | --- | --- |"]
    for part, role in PARTS.items():
        rows.append(f"| `{part}` | {role} | {', '.join(by_part.get(part, [])) or '-'} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if an import breaks the layering rules")
    ap.add_argument("--figure", default=None, metavar="PATH", help="draw the part graph (svg or png)")
    ap.add_argument("--markdown", action="store_true", help="print the table of parts and modules")
    ap.add_argument("--doc", default=None, metavar="PATH",
                    help="rewrite the module table of this markdown file (between its table markers)")
    args = ap.parse_args(argv)
    if args.markdown:
        print(module_table())
        return 0
    if args.doc:
        doc = Path(args.doc)
        text = doc.read_text(encoding="utf-8")
        head, sep, rest = text.partition(TABLE_BEGIN)
        _, sep2, tail = rest.partition(TABLE_END)
        if not (sep and sep2):
            print(f"{doc}: no {TABLE_BEGIN} ... {TABLE_END} markers", file=sys.stderr)
            return 2
        doc.write_text(f"{head}{TABLE_BEGIN}\n{module_table()}\n{TABLE_END}{tail}", encoding="utf-8")
    bad = violations()
    if args.figure:
        draw(Path(args.figure))
    for line in bad:
        print(line)
    if args.check and bad:
        return 1
    if not bad:
        print(f"layering holds: {len(module_graph())} modules, {len(part_graph())} part-to-part imports")
    return 0


if __name__ == "__main__":
    sys.exit(main())
