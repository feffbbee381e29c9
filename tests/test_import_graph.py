"""Every import among autorig's modules points down: the import graph has no cycle.

The graph is read from the source with :mod:`ast`, not by importing, and takes every
``import`` statement wherever it stands: most of autorig imports inside functions (heavy
dependencies load lazily), and a lazy import that closes a circle is still a circle a
reader has to follow both ways. An edge goes to the most specific module named
(``from autorig.io import gltf`` is an edge to ``autorig.io.gltf``; ``from autorig.io.gltf
import X`` too); the parent packages that Python also runs are not edges, since their
``__init__`` files import nothing of their children but ``autorig.geometry``'s and
``autorig.models``', which count through their own import statements.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def module_files(root: Path, package: str = "autorig") -> dict[str, Path]:
    """``{dotted module name: file}`` for every .py file of ``package`` under ``root``."""
    out = {}
    for f in sorted((root / package).rglob("*.py")):
        parts = list(f.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def import_graph(root: Path, package: str = "autorig") -> dict[str, set[str]]:
    """``{module: modules of the package it imports}``, from every import statement in it."""
    mods = module_files(root, package)

    def owner(name: str) -> str | None:
        # "autorig.io.gltf.read_rigged_gltf" -> "autorig.io.gltf": the longest prefix that is a module.
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, f in mods.items():
        here = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here[: len(here) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                names = [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for n in names:
                if n == package or n.startswith(package + "."):
                    t = owner(n)
                    if t is not None and t != mod:
                        targets.add(t)
        graph[mod] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _describe(graph: dict[str, set[str]], comp: list[str]) -> str:
    inside = set(comp)
    return "; ".join(f"{m} -> {', '.join(sorted(graph[m] & inside))}" for m in comp)


def test_autorig_has_no_import_cycles():
    graph = import_graph(REPO_ROOT)
    assert len(graph) > 50 and "autorig.commands.rig_batch" in graph["autorig.commands.rig"]  # a lazy import
    found = cycles(graph)
    assert not found, "import cycles (move what both sides need to a lower module):\n" + "\n".join(
        _describe(graph, c) for c in found)


def test_the_pipeline_sits_above_the_modules_it_is_built_from():
    """``autorig.pipeline`` orchestrates; its stage types, input checks, errors, networks, geometry
    and self-check live below it, and none of them imports it back (lazily neither), even where
    that would close no circle."""
    graph = import_graph(REPO_ROOT)
    assert {"autorig.stages", "autorig.errors", "autorig.io.validate", "autorig.models.loader",
            "autorig.geometry.mesh_ops"} <= graph["autorig.pipeline"]
    below = [m for m in graph if m in ("autorig.stages", "autorig.errors", "autorig.skeleton")
             or m.startswith(("autorig.io", "autorig.geometry", "autorig.models", "autorig.selfcheck"))]
    assert "autorig.io.atomic" in below and "autorig.selfcheck.stage" in below
    assert [m for m in below if "autorig.pipeline" in graph[m]] == []


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_a_lazy_or_relative_import_that_closes_a_circle_is_found(tmp_path):
    """The checker itself: the two shapes of circle autorig had (a function-level import back,
    three modules round) are found, and a tree whose arrows all point down passes."""
    _write(tmp_path, {
        "autorig/__init__.py": "",
        "autorig/io/__init__.py": "",
        "autorig/io/character.py": "def load():\n    from autorig.io.gltf import read\n",
        "autorig/io/gltf.py": "from .look import add\n\ndef read():\n    from autorig.io import character\n",
        "autorig/io/look.py": "import numpy as np\n\ndef add():\n    from ..io.gltf import helper\n",
        "autorig/commands/__init__.py": "",
        "autorig/commands/rig.py": "from autorig.commands import rig_batch\n",
        "autorig/commands/rig_batch.py": "def one():\n    import autorig.commands.rig as r\n",
        "autorig/commands/low.py": "from autorig.io.gltf import read\nfrom autorig import io\n",
    })
    graph = import_graph(tmp_path)
    assert graph["autorig.io.look"] == {"autorig.io.gltf"}  # "..io.gltf" resolved, numpy left out
    assert graph["autorig.commands.low"] == {"autorig.io.gltf", "autorig.io"}
    assert cycles(graph) == [["autorig.commands.rig", "autorig.commands.rig_batch"],
                             ["autorig.io.character", "autorig.io.gltf", "autorig.io.look"]]
    # Every arrow down: the shared helper moved to a module that imports neither side.
    _write(tmp_path, {
        "autorig/io/gltf.py": "from .look import add\nfrom autorig.io.shared import helper\n",
        "autorig/io/look.py": "from autorig.io.shared import helper\n",
        "autorig/io/shared.py": "import numpy\n",
        "autorig/commands/rig_batch.py": "from autorig.commands.low import read\n",
    })
    assert cycles(import_graph(tmp_path)) == []
