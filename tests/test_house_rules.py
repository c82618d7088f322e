"""House rules of the sources, checked from the text with :mod:`ast` (issue #23, item 7).

* No module under ``src/appell`` is longer than 800 lines (split by concept instead).
* Every public function and method with more than one argument (besides ``self``/``cls``)
  has a numpydoc ``Parameters`` section that describes each of its arguments (``a, b : float``
  describes both; ``_``-prefixed arguments, unused by convention, need none).

Public: named in ``__all__`` of a public module (no path component starting with ``_``), a
name re-exported there checked where it is defined; of a public class, its public methods
and its constructor (the class docstring or ``__init__``'s documents the constructor's
parameters, numpydoc's convention). The commands of :mod:`appell.cli` are exempt: their
docstring is the ``--help`` text and each option carries its own help
(``typer.Option(help=...)``).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "appell"
MAX_LINES = 800

#: Modules still over the limit, being split in parallel work (a shrinking list: remove a
#: module once it is split; the test fails while a listed module is already short enough).
_LONG_PENDING: set[str] = set()

#: Public callables still without a Parameters section (``module:qualname``), a shrinking
#: list kept for work in parallel: document one, remove it here; the test fails while a
#: listed one is documented. Empty: every public callable is documented.
_UNDOCUMENTED_PENDING: set[str] = set()

_PARAMETERS = re.compile(r"^\s*Parameters\s*\n\s*-{10,}\s*$", re.MULTILINE)


def _modules() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_public(path: Path) -> bool:
    parts = path.relative_to(SRC).with_suffix("").parts
    return not any(p.startswith("_") and p != "__init__" for p in parts)


def _path_of(module: str) -> Path | None:
    base = SRC.parent.joinpath(*module.split("."))
    for cand in (base.with_suffix(".py"), base / "__init__.py"):
        if cand.is_file():
            return cand
    return None


_TREES: dict[Path, ast.Module] = {}


def _tree(path: Path) -> ast.Module:
    if path not in _TREES:
        _TREES[path] = ast.parse(path.read_text(encoding="utf-8"))
    return _TREES[path]


def _all(tree: ast.Module) -> list[str]:
    for node in tree.body:
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets) and node.value is not None:
                return list(ast.literal_eval(node.value))
    return []


def _definition(path: Path, name: str, depth: int = 0) -> tuple[Path, ast.AST] | None:
    """The top-level ``def``/``class`` of ``name`` in the module at ``path``, following re-exports."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in _tree(path).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == name:
            return path, node
        if isinstance(node, ast.ImportFrom) and depth < 8:
            for alias in node.names:
                if (alias.asname or alias.name) != name:
                    continue
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                target = _path_of(source) if source.startswith("appell") else None
                return _definition(target, alias.name, depth + 1) if target else None
    return None


def _n_arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef, *, method: bool) -> int:
    return len(_arguments(fn, method=method))


def _is_property_like(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    for d in fn.decorator_list:
        text = ast.unparse(d)
        if text in ("property", "cached_property", "functools.cached_property", "overload", "typing.overload"):
            return True
        if text.endswith((".setter", ".deleter")):
            return True
    return False


def _is_cli_command(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any(ast.unparse(d).startswith(("app.command", "app.callback")) for d in fn.decorator_list)


def _documented_names(node: ast.AST) -> set[str] | None:
    """The names a numpydoc ``Parameters`` section describes (``a, b : float`` gives both), or None."""
    doc = ast.get_docstring(node, clean=True)  # type: ignore[arg-type]
    match = _PARAMETERS.search(doc or "")
    if doc is None or match is None:
        return None
    lines = doc[match.end() :].splitlines()
    names: set[str] = set()
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and lines[i + 1].strip() and set(lines[i + 1].strip()) == {"-"}:
            break  # the next section
        if line and not line[0].isspace():
            names.update(n.strip().lstrip("*") for n in line.split(" : ", 1)[0].split(","))
    return names


def _arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef, *, method: bool) -> list[str]:
    """The arguments a docstring must describe (not ``self``/``cls``, not ``_``-prefixed ones)."""
    a = fn.args
    names = [x.arg for x in [*a.posonlyargs, *a.args, *a.kwonlyargs]]
    names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
    is_static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in fn.decorator_list)
    if method and not is_static and names and names[0] in ("self", "cls"):
        names = names[1:]
    return names


def _documents_parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef, *docs: ast.AST, method: bool) -> bool:
    """Whether one of ``docs`` has a Parameters section naming every argument of ``fn``."""
    wanted = {n for n in _arguments(fn, method=method) if not n.startswith("_")}
    return any((names := _documented_names(d)) is not None and wanted <= names for d in docs)


def _inherited(path: Path, cls: ast.ClassDef, name: str, depth: int = 0) -> list[ast.AST]:
    """The method ``name`` of ``cls``'s base classes defined in the same module (an override inherits its docs)."""
    out: list[ast.AST] = []
    classes = {n.name: n for n in _tree(path).body if isinstance(n, ast.ClassDef)}
    for base in cls.bases:
        parent = classes.get(ast.unparse(base))
        if parent is None or depth > 8:
            continue
        out += [m for m in parent.body if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) and m.name == name]
        out += _inherited(path, parent, name, depth + 1)
    return out


def _public_callables() -> Iterator[tuple[str, bool]]:
    """``("module:qualname", documented)`` of every public callable with more than one argument."""
    seen: set[str] = set()
    for path in _modules():
        if not _is_public(path):
            continue
        for name in _all(_tree(path)):
            found = _definition(path, name)
            if found is None:
                continue
            where, node = found
            module = _module_name(where)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                key = f"{module}:{node.name}"
                if key not in seen and _n_arguments(node, method=False) > 1 and not _is_cli_command(node):
                    seen.add(key)
                    yield key, _documents_parameters(node, node, method=False)
            elif isinstance(node, ast.ClassDef):
                for item in node.body:
                    if not isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) or _is_property_like(item):
                        continue
                    if item.name.startswith("_") and item.name != "__init__":
                        continue
                    key = f"{module}:{node.name}.{item.name}"
                    if key in seen or _n_arguments(item, method=True) <= 1:
                        continue
                    seen.add(key)
                    docs = (item, node) if item.name == "__init__" else (item, *_inherited(where, node, item.name))
                    yield key, _documents_parameters(item, *docs, method=True)


def test_no_module_is_over_800_lines() -> None:
    long = {}
    for path in _modules():
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_LINES:
            long[path.relative_to(SRC).as_posix()] = n
    new = {k: v for k, v in long.items() if k not in _LONG_PENDING}
    assert not new, f"modules over {MAX_LINES} lines (split them by concept): {new}"
    done = sorted(_LONG_PENDING - set(long))
    assert not done, f"now at most {MAX_LINES} lines: remove from _LONG_PENDING: {done}"


def test_the_checks_see_what_they_should() -> None:
    # a re-export is checked where it is defined: appell.cli names staged_output of appell.cli._shared
    found = _definition(SRC / "cli" / "__init__.py", "staged_output")
    assert found is not None and found[0] == SRC / "cli" / "_shared.py"
    keys = dict(_public_callables())
    # a method with two arguments, a constructor documented in its class docstring, a function
    assert "appell.motion.paths:Path.sample" not in keys  # one argument besides self
    assert keys["appell.motion.paths:Path.__init__"] is True
    assert "appell.models.rotations:frame_rotations" in keys
    assert _PARAMETERS.search("Do.\n\n    Parameters\n    ----------\n    x : float\n")
    assert not _PARAMETERS.search("Do.\n\n    Parameters: x\n")
    # every argument must be described: a section naming only some of them is not enough
    fn = ast.parse(
        'def f(a, b, *, c=1, **kw):\n    """F.\n\n    Parameters\n    ----------\n    a, b : float\n'
        '        The two.\n    **kw\n        More.\n\n    Returns\n    -------\n    c : int\n    """\n'
    ).body[0]
    assert isinstance(fn, ast.FunctionDef)
    assert _documented_names(fn) == {"a", "b", "kw"}
    assert not _documents_parameters(fn, fn, method=False)  # c is not described


@pytest.mark.parametrize("rule", ["documented", "pending"])
def test_public_multi_argument_callables_have_a_parameters_section(rule: str) -> None:
    found = dict(_public_callables())
    if rule == "documented":
        missing = sorted(k for k, ok in found.items() if not ok and k not in _UNDOCUMENTED_PENDING)
        why = "public callables without a numpydoc Parameters section describing every argument:\n"
        assert not missing, why + "\n".join(missing)
    else:
        done = sorted(k for k in _UNDOCUMENTED_PENDING if found.get(k, True))
        assert not done, "documented (or gone) now: remove from _UNDOCUMENTED_PENDING:\n" + "\n".join(done)
