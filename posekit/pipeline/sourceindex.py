"""The posekit source as an index of names: for every module, what each top-level name is
bound to (a definition, an import of a posekit module or definition) and which statements run
on import. :mod:`posekit.pipeline.codeversion` follows names through it.

Example:
    >>> from posekit.pipeline.codeversion import _root
    >>> package = Package(_root(None))
    >>> package.resolve("posekit.pipeline.plan", "build_plan")
    ('def', 'posekit.pipeline.plan', 'build_plan')
    >>> package.resolve("posekit.pipeline.plan", "SCHEME")
    ('def', 'posekit.pipeline.codeversion', 'SCHEME')
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

__all__ = ["Module", "Package", "absolute_source", "bind_imports"]


@dataclass
class Module:
    """One posekit module's top level: what each name is bound to."""

    name: str
    is_package: bool
    defs: dict[str, list[ast.stmt]] = field(default_factory=dict)
    #: local name -> ("module", dotted) or ("from", module, attribute)
    imports: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: statements that run on import and bind no name (``matplotlib.use("Agg")``)
    other: list[ast.stmt] = field(default_factory=list)


_Tree = TypeVar("_Tree", bound=ast.AST)


def _strip_docstrings(tree: _Tree) -> _Tree:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
    return tree


def absolute_source(module: Module, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    parts = module.name.split(".")
    base = parts if module.is_package else parts[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def bind_imports(module: Module, node: ast.stmt, into: dict[str, tuple[str, ...]]) -> None:
    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name.split(".")[0] != "posekit":
                continue
            if alias.asname:
                into[alias.asname] = ("module", alias.name)
            else:
                into["posekit"] = ("module", "posekit")
    elif isinstance(node, ast.ImportFrom):
        source = absolute_source(module, node)
        if source.split(".")[0] != "posekit":
            return
        for alias in node.names:
            into[alias.asname or alias.name] = ("from", source, alias.name)


def _type_checking_only(stmt: ast.If) -> bool:
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``) with no ``else``: false at run time."""
    test = stmt.test
    name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", None)
    return name == "TYPE_CHECKING" and not stmt.orelse


def _index_body(module: Module, body: Iterable[ast.stmt]) -> None:
    for stmt in body:
        if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            module.defs.setdefault(stmt.name, []).append(stmt)
        elif isinstance(stmt, ast.Import | ast.ImportFrom):
            bind_imports(module, stmt, module.imports)
        elif isinstance(stmt, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
            names = [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
            for name in names:
                module.defs.setdefault(name, []).append(stmt)
            if not names:
                module.other.append(stmt)
        elif isinstance(stmt, ast.If) and _type_checking_only(stmt):
            # ``if TYPE_CHECKING:`` never runs: its imports bind names for resolution only
            _index_body(module, stmt.body)
        elif isinstance(stmt, ast.If | ast.Try):
            # ``if sys.version_info ...:`` / ``try: import x``: the bodies bind names; the test
            # runs
            module.other.append(stmt)
            _index_body(module, stmt.body)
            _index_body(module, stmt.orelse)
            for handler in getattr(stmt, "handlers", []):
                _index_body(module, handler.body)
            _index_body(module, getattr(stmt, "finalbody", []))
        else:
            module.other.append(stmt)


class Package:
    """The posekit source under ``root`` (the folder that holds ``posekit/``), parsed once."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.modules: dict[str, Module] = {}
        for path in sorted((self.root / "posekit").rglob("*.py")):
            rel = path.relative_to(self.root).with_suffix("")
            parts = list(rel.parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            module = Module(".".join(parts), is_package)
            tree = _strip_docstrings(ast.parse(path.read_text(encoding="utf-8"), str(path)))
            _index_body(module, tree.body)
            self.modules[module.name] = module

    def resolve(self, module: str, name: str, depth: int = 0) -> tuple[str, ...] | None:
        """What ``name`` means at the top level of ``module``: ``("def", module, name)``,
        ``("module", dotted)``, or None (a builtin or a library name)."""
        mod = self.modules.get(module)
        if mod is None or depth > 20:
            return None
        if name in mod.defs:
            return ("def", module, name)
        bound = mod.imports.get(name)
        if bound is None:
            if f"{module}.{name}" in self.modules:  # a submodule, bound by being imported
                return ("module", f"{module}.{name}")
            return None
        return self.follow(bound, depth)

    def follow(self, bound: tuple[str, ...], depth: int) -> tuple[str, ...] | None:
        if bound[0] == "module":
            return bound if bound[1] in self.modules else None
        _, source, attr = bound
        if f"{source}.{attr}" in self.modules:
            return ("module", f"{source}.{attr}")
        return self.resolve(source, attr, depth + 1)
