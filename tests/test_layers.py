"""The import graph of the first-level packages is the picture of docs/design.md (issue #23, item 1).

The graph is built here from the sources with :mod:`ast`: every ``import`` and
``from ... import`` of ``appell`` anywhere in a module (module level, inside functions and in
``if TYPE_CHECKING:`` blocks alike), folded to first-level packages (``appell.models``,
``appell.simulate``, ...; a top-level module counts as itself).
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "appell"
DESIGN = ROOT / "docs" / "design.md"


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _unit(module: str) -> str:
    """``appell.models.base`` -> ``models``; ``appell.scenario`` -> ``scenario``; ``appell`` -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _is_submodule(name: str) -> bool:
    return (SRC / f"{name}.py").is_file() or (SRC / name / "__init__.py").is_file()


def _imported(node: ast.AST, package: str) -> list[str]:
    """The appell modules an import statement names (``from appell import x`` names ``appell.x``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        base = package.split(".")[: len(package.split(".")) - node.level + 1]
        module = ".".join(base + ([node.module] if node.module else []))
    else:
        module = node.module or ""
    if module == "appell":  # a subpackage by name, or a name of appell's __init__ (ignored)
        return [f"appell.{a.name}" for a in node.names if _is_submodule(a.name)]
    return [module]


def package_graph() -> dict[str, dict[str, list[str]]]:
    """``graph[a][b]``: the modules of package ``a`` (with line numbers) that import package ``b``."""
    graph: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for path in sorted(SRC.rglob("*.py")):
        module = _module_name(path)
        package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
        source = _unit(module)
        if not source:  # appell/__init__.py: the public face, above everything
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            for target in _imported(node, package):
                if target == "appell" or not target.startswith("appell."):
                    continue
                dest = _unit(target)
                if dest != source:
                    graph[source][dest].append(f"{module}:{node.lineno}")
    return graph


def _cycles(graph: dict[str, dict[str, list[str]]]) -> list[list[str]]:
    """Strongly connected components of more than one package (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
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

    nodes = set(graph) | {w for ws in graph.values() for w in ws}
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def _documented_layers() -> list[set[str]]:
    """The lines of the layers picture of docs/design.md, top first (names left of ``|``)."""
    text = DESIGN.read_text(encoding="utf-8")
    section = text.split("## Layers", 1)[1]
    block = section.split("```", 2)[1]
    return [set(line.split("|")[0].split()) for line in block.strip().splitlines() if "|" in line]


def _documented_mutual_pairs() -> set[tuple[str, str]]:
    match = re.search(r"<!-- mutual pairs: (.*?) -->", DESIGN.read_text(encoding="utf-8"))
    assert match, "docs/design.md lists the allowed mutual pairs in a '<!-- mutual pairs: ... -->' line"
    listed = match.group(1).strip()
    if listed == "none":
        return set()
    return {tuple(sorted(p.strip().split("<->"))) for p in listed.split(",")}  # type: ignore[misc]


def test_the_graph_sees_module_level_function_level_and_type_only_imports():
    graph = package_graph()
    # module level: the models build on the engine
    assert any(s.startswith("appell.models.base:") for s in graph["models"]["mechanics"])
    # function level: the compiled module writer imports the emitters inside a function
    assert any(s.startswith("appell.simulate.jit.module:") for s in graph["simulate"]["codegen"])
    # type only: the path follower's annotations name the path types of appell.motion
    assert any(s.startswith("appell.control.pathfollow:") for s in graph["control"]["motion"])


def test_no_import_cycle_among_first_level_packages():
    graph = package_graph()
    assert _cycles(graph) == []


def test_mutual_pairs_are_exactly_the_documented_ones():
    graph = package_graph()
    mutual = {tuple(sorted((a, b))) for a in graph for b in graph[a] if a in graph.get(b, {})}
    assert mutual == _documented_mutual_pairs()
    assert len(mutual) <= 2


def test_every_import_points_down_the_documented_layers():
    layers = _documented_layers()
    level = {name: len(layers) - i for i, line in enumerate(layers) for name in line}
    graph = package_graph()
    packages = {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}
    packages |= {p.stem for p in SRC.glob("*.py") if not p.stem.startswith("__")}
    missing = {p for p in packages | set(graph) if p not in level}
    assert not missing, f"packages missing from the picture of docs/design.md: {sorted(missing)}"
    upward = [
        f"{a} -> {b} ({', '.join(sorted(set(where))[:3])})"
        for a, targets in graph.items()
        for b, where in targets.items()
        if level[a] <= level[b]
    ]
    assert upward == [], "imports that do not point down:\n" + "\n".join(upward)
