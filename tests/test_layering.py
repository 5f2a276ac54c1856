"""Layering guard (docs: DESIGN.md "Layering"): bpy stays in the Blender layer, no cycles.

Static and bpy-free: every ``.py`` file of ``datagen/``, ``pipeline/``, ``addon/`` and the entry
scripts is parsed with :mod:`ast` (nothing is imported), so the walk also sees lazy imports
inside functions, ``try:`` blocks and the like. What it cannot see: imports by string
(``importlib.import_module``, ``runpy``), which the code uses only for CLI dispatch.

Code under ``if __name__ == "__main__":`` is attributed to a separate node ``<module>:__main__``:
when ``python -m pkg.mod`` runs it, it runs in the module ``__main__``, not in ``pkg.mod`` (a
``pkg.mod`` imported from there is a second, fresh module), and importing ``pkg.mod`` never
runs it. So such an entry-point dispatch (e.g. ``python -m datagen.retarget`` handing over to a
CLI that lives in the Blender layer and imports ``datagen.retarget``) is an edge in the graph
but cannot close a cycle. Its imports still count for the bpy and datagen -> pipeline rules.
"""

from __future__ import annotations

import ast
import fnmatch
import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: Top-level packages whose modules make up the import graph.
PACKAGES = ("datagen", "pipeline", "addon", "demo")

#: Entry scripts (run as files, never imported) that are parsed as well, as glob patterns.
ENTRY_SCRIPTS = ("scripts/*.py", "benchmarks/*.py", "blend_templates/*.py", "tests/blender_scripts/*.py",
                 "tests/scripts/*.py")

#: Modules that exist only inside Blender.
BLENDER_MODULES = frozenset({"bpy", "bmesh", "mathutils", "bpy_extras", "addon_utils"})

#: Where a Blender module may be imported: the Blender layer, the add-on, and the entry scripts
#: that Blender runs (``blender -b --python FILE`` or bpy-as-a-module scripts). Explicit on
#: purpose: a new Blender entry script is added here, not matched by accident.
BLENDER_ALLOWED = (
    "datagen/blender/*",
    "addon/*",
    "blend_templates/*.py",  # build the shipped .blend templates inside Blender
    "tests/blender_scripts/*.py",  # run by tests through the Blender binary
    "scripts/screenshot_panel.py",  # renders the add-on panel inside Blender
    "scripts/derive_face_landmarks.py",  # derives the Quaternius landmarks from the mesh Blender imports
    "scripts/face_landmarks_sheet.py",  # renders docs/face_landmarks_closeups.png
    "scripts/video_sheet.py",  # imports a sequence file as Blender does, draws docs/video_import_strip.jpg
    "scripts/bodies_sheet.py",  # renders docs/bodies_tpose_sheet.png and docs/bodies_motion_sheet.png
    "benchmarks/*.py",  # benchmarks run inside Blender (bpy module)
)

#: datagen files allowed to import pipeline: none. The demo, which runs the estimators on generated
#: data, is the top-level ``demo`` package, above both (it may import datagen and pipeline).
DATAGEN_MAY_IMPORT_PIPELINE: frozenset[str] = frozenset()


@dataclass(frozen=True)
class Import:
    """One imported module name (absolute, dotted), where it was imported."""

    file: str  # repository-relative, forward slashes
    line: int
    module: str  # importing module (``pkg.mod`` or ``pkg.mod:__main__``); the path for entry scripts
    target: str  # imported name, resolved to the deepest known module for internal imports
    text: str  # the import statement as written

    def where(self) -> str:
        return f"{self.file}:{self.line}: {self.text}"


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def source_files() -> dict[str, Path]:
    """repository-relative path -> file, for the packages and the entry scripts."""
    files = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            files[_rel(path)] = path
    for pattern in ENTRY_SCRIPTS:
        for path in sorted(ROOT.glob(pattern)):
            files[_rel(path)] = path
    return files


def module_name(rel: str) -> str | None:
    """Dotted module name of a package file (``datagen/mocap/__init__.py`` -> ``datagen.mocap``)."""
    parts = rel[: -len(".py")].split("/")
    if parts[0] not in PACKAGES:
        return None
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_main_guard(node: ast.stmt) -> bool:
    """``if __name__ == "__main__":``."""
    if not isinstance(node, ast.If) or not isinstance(node.test, ast.Compare):
        return False
    t = node.test
    operands = [t.left, *t.comparators]
    return (len(t.ops) == 1 and isinstance(t.ops[0], ast.Eq)
            and any(isinstance(o, ast.Name) and o.id == "__name__" for o in operands)
            and any(isinstance(o, ast.Constant) and o.value == "__main__" for o in operands))


def _import_nodes(tree: ast.Module) -> Iterator[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement anywhere in the file, and whether it is under the ``__main__`` guard."""
    main_nodes: set[int] = set()
    for stmt in tree.body:
        if _is_main_guard(stmt):
            main_nodes.update(id(n) for n in ast.walk(stmt))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node, id(node) in main_nodes


class Graph:
    """Imports of every parsed file and the module-level import graph between package modules."""

    def __init__(self) -> None:
        self.files = source_files()
        self.modules = {m: rel for rel in self.files if (m := module_name(rel))}
        self.imports: list[Import] = []
        for rel, path in self.files.items():
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=rel)
            self.imports.extend(self._imports_of(rel, tree))

    def _deepest(self, dotted: str) -> str:
        """The longest prefix of ``dotted`` that is a known module (itself if external)."""
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            if ".".join(parts[:n]) in self.modules:
                return ".".join(parts[:n])
        return dotted

    def _imports_of(self, rel: str, tree: ast.Module) -> Iterator[Import]:
        mod = module_name(rel)
        is_pkg = rel.endswith("/__init__.py")
        for node, in_main in _import_nodes(tree):
            src = (f"{mod}:__main__" if in_main else mod) if mod else rel
            text = ast.unparse(node)
            if isinstance(node, ast.Import):
                for alias in node.names:
                    yield Import(rel, node.lineno, src, self._deepest(alias.name), text)
                continue
            if node.level:  # relative: resolve against the importing module's package
                if mod is None:
                    continue  # not in a package (entry scripts do not use relative imports)
                package = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base_parts = package[: len(package) - (node.level - 1)]
                base = ".".join([*base_parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                # ``from pkg import name``: the submodule when ``name`` is one, else the package
                target = sub if sub in self.modules else self._deepest(base)
                yield Import(rel, node.lineno, src, target, text)

    def edges(self) -> dict[str, dict[str, Import]]:
        """module -> {imported module -> first import}, between package modules only.

        ``from . import x`` in ``pkg/__init__.py`` is ``pkg -> pkg.x``; ``from pkg import y`` in
        ``pkg.x`` (``y`` not a submodule) is ``pkg.x -> pkg``. Both count, nothing is excluded:
        the usual re-export pattern (an ``__init__`` importing its submodules) is a cycle only
        when such a submodule also takes a name from that ``__init__``, which no module here does
        (``datagen.dataset.reader`` takes ``__version__`` from ``datagen``, whose ``__init__``
        imports no submodule). A submodule that needs a re-exported name imports it from the
        submodule that defines it.
        """
        out: dict[str, dict[str, Import]] = {}
        for imp in self.imports:
            src = imp.module
            if src not in self.modules and not src.endswith(":__main__"):
                continue  # an entry script: nothing imports it, so it is in no cycle
            if imp.target not in self.modules or imp.target == src:
                continue
            out.setdefault(src, {}).setdefault(imp.target, imp)
        return out


def strongly_connected(edges: dict[str, dict[str, Import]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one node (iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    comps: list[list[str]] = []
    nodes = sorted(set(edges) | {t for ts in edges.values() for t in ts})
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(sorted(edges.get(root, {}))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, {})))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))
    return comps


def cycle_in(comp: list[str], edges: dict[str, dict[str, Import]]) -> list[str]:
    """One shortest cycle through the first node of a strongly connected component."""
    members = set(comp)
    start = comp[0]
    prev: dict[str, str] = {}
    frontier = [start]
    while frontier:  # breadth first, inside the component
        nxt = []
        for v in frontier:
            for w in sorted(edges.get(v, {})):
                if w not in members:
                    continue
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [*reversed(path), start]
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start} in {comp}")


def _matches(rel: str, patterns: tuple[str, ...] | frozenset[str]) -> bool:
    return any(fnmatch.fnmatchcase(rel, p) for p in patterns)


_GRAPH: Graph | None = None


def graph() -> Graph:
    global _GRAPH
    if _GRAPH is None:
        _GRAPH = Graph()
    return _GRAPH


def test_blender_modules_only_in_the_blender_layer() -> None:
    bad = [imp for imp in graph().imports
           if imp.target.split(".")[0] in BLENDER_MODULES and not _matches(imp.file, BLENDER_ALLOWED)]
    assert not bad, ("Blender modules imported outside datagen/blender/, addon/ and the Blender entry scripts "
                     "(move the code into datagen/blender/, or list a new Blender entry script in "
                     "BLENDER_ALLOWED):\n" + "\n".join(imp.where() for imp in bad))


def test_datagen_does_not_import_pipeline() -> None:
    bad = [imp for imp in graph().imports
           if imp.file.startswith("datagen/") and imp.target.split(".")[0] == "pipeline"
           and imp.file not in DATAGEN_MAY_IMPORT_PIPELINE]
    assert not bad, "datagen imports pipeline (the dependency goes the other way):\n" + "\n".join(
        imp.where() for imp in bad)


def test_nothing_imports_the_demo() -> None:
    """``demo`` is the top layer: neither datagen, pipeline nor the add-on import it."""
    bad = [imp for imp in graph().imports
           if imp.file.startswith(("datagen/", "pipeline/", "addon/")) and imp.target.split(".")[0] == "demo"]
    assert not bad, "the demo is imported from below it:\n" + "\n".join(imp.where() for imp in bad)


#: datagen's packages in flow order (docs/architecture.md): each imports only those before it.
DATAGEN_LAYERS = ("core", "render", "mocap", "bodies", "retarget", "dataset", "blender", "cli")

#: Upward imports on purpose: (importing module, imported package) with the reason.
DATAGEN_UPWARD_ALLOWED = {
    # the generation driver renders in this process when it runs inside Blender (lazy import)
    ("datagen.dataset.generate", "blender"): "in-process rendering inside Blender",
}


def _datagen_layer(module: str) -> str | None:
    parts = module.split(":")[0].split(".")
    return parts[1] if len(parts) > 2 and parts[0] == "datagen" and parts[1] in DATAGEN_LAYERS else None


def test_datagen_layers_import_only_downwards() -> None:
    """``python -m`` shims (``pkg/__main__.py``, ``__main__`` blocks) may hand over to ``datagen.cli``."""
    bad = []
    for imp in graph().imports:
        src, dst = _datagen_layer(imp.module), _datagen_layer(imp.target)
        if src is None or dst is None or imp.module.endswith("__main__"):
            continue
        if (DATAGEN_LAYERS.index(dst) > DATAGEN_LAYERS.index(src)
                and (imp.module.split(":")[0], dst) not in DATAGEN_UPWARD_ALLOWED):
            bad.append(imp)
    assert not bad, "datagen imports against the flow (DATAGEN_LAYERS):\n" + "\n".join(imp.where() for imp in bad)


#: The two estimators share code only through ``pipeline.common``; the command lines
#: (``pipeline.cli``) sit on top of both.
ESTIMATOR_PACKAGES = ("pipeline.selfocc", "pipeline.fisheye")


def _package_of(module: str) -> str | None:
    name = module.split(":")[0]
    return next((p for p in ESTIMATOR_PACKAGES if name == p or name.startswith(p + ".")), None)


def test_estimators_do_not_import_each_other() -> None:
    bad = [imp for imp in graph().imports
           if _package_of(imp.module) and _package_of(imp.target)
           and _package_of(imp.module) != _package_of(imp.target)]
    assert not bad, ("pipeline.selfocc and pipeline.fisheye import each other (share code through "
                     "pipeline.common):\n" + "\n".join(imp.where() for imp in bad))


def test_pipeline_common_imports_no_estimator() -> None:
    bad = [imp for imp in graph().imports
           if imp.module.split(":")[0].startswith("pipeline.common")
           and imp.target.split(".")[:2] in (["pipeline", "selfocc"], ["pipeline", "fisheye"], ["pipeline", "cli"])]
    assert not bad, "pipeline.common imports an estimator or the CLI:\n" + "\n".join(imp.where() for imp in bad)


def test_no_import_cycles() -> None:
    edges = graph().edges()
    reports = []
    for comp in strongly_connected(edges):
        chain = cycle_in(comp, edges)
        lines = [" -> ".join(chain)]
        lines += [f"    {edges[a][b].where()}" for a, b in itertools.pairwise(chain)]
        if len(comp) > len(chain) - 1:
            lines.append(f"    (strongly connected: {', '.join(comp)})")
        reports.append("\n".join(lines))
    assert not reports, "import cycles (lazy imports inside functions count):\n" + "\n".join(reports)


def test_graph_builder_finds_known_edges() -> None:
    """The guard must not pass because the graph is empty or misresolved."""
    g = graph()
    edges = g.edges()
    assert len(g.modules) > 50 and sum(map(len, edges.values())) > 100
    assert "datagen.dataset.config" in edges["datagen.dataset.generate"]  # from datagen.dataset.config import ...
    assert "datagen.mocap.bvh" in edges["datagen.mocap"]  # from .bvh import ... in a package __init__
    assert "datagen.core.files" in edges["pipeline.selfocc.front_end.part_detector"]  # absolute from-import
    # lazy, inside a function:
    assert "pipeline.selfocc.front_end.pictorial" in edges["pipeline.selfocc.front_end.detect"]
    assert "datagen.blender.compat" in edges["datagen.blender.retarget"]  # from . import compat / .compat
    assert "addon.operators" in edges["addon"]  # from . import operators, panels, ...
    # a Blender import is seen, with its line
    assert any(i.file == "datagen/blender/compat.py" and i.target == "bpy" for i in g.imports)
    # the Tarjan pass finds a planted cycle, and its chain
    planted = {"a": {"b": None}, "b": {"c": None}, "c": {"a": None, "d": None}, "d": {}}
    comps = strongly_connected(planted)  # type: ignore[arg-type]
    assert comps == [["a", "b", "c"]]
    assert cycle_in(comps[0], planted) == ["a", "b", "c", "a"]  # type: ignore[arg-type]
