"""Code versions: the hash of the posekit definitions a stage can execute.

A stage's code version is derived from its source, not declared: starting from the stage's
run function, :func:`reach` follows every name it uses into the posekit definitions that
name resolves to (functions, classes, methods, module-level constants, through ``import`` and
``from ... import`` statements and attribute chains such as ``corruption.parse``), then the
names those use, to a fixed point. Each definition reached is hashed as its AST with
docstrings removed, so comments, docstrings and formatting never change a version, and a
definition that nothing reaches (a new helper) never enters one. Library code is not
followed: the library versions that matter are part of a node's key on their own
(:mod:`posekit.pipeline.stages`).

Where a definition lives is not part of the version: each one is hashed under its name
(and, when two reached definitions share the name, a hash of its own content), and in its AST an
attribute chain through posekit modules (``corruption.text.parse``) is replaced by the name it
reaches, an import from posekit by the definitions it binds. Moving definitions between
modules, or renaming a module, changes no version; editing what runs does.

A process parses the package once (per root) and walks and hashes each definition once:
later versions in the same process reuse what earlier ones computed (a hash by the tags its
names looked up), so the versions of a whole plan cost little more than the largest one.

Calls through objects (``store.read_table(...)``, ``self.corruption.start(...)``) are
resolved by name, since the static type of ``store`` is unknown: a reached class contributes
the methods whose names the reached code accesses as attributes anywhere, every dunder
method (Python calls those implicitly), and its header (bases, decorators, class-level
assignments). A class with a base outside posekit (a gymnasium wrapper, an SB3 callback, a
pydantic model) is included whole, because the library calls its methods by names that
posekit code never spells.

Example:
    >>> from posekit.pipeline.codeversion import reach
    >>> covered = reach("posekit.evaluation", "episode_metrics")
    >>> ("posekit.reward", "pose_error") in covered.definitions
    True
    >>> ("posekit.reward", "DEFAULT_ALPHA") in covered.definitions
    True
"""

from __future__ import annotations

import ast
import copy
import hashlib
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TypeGuard

from posekit.pipeline.sourceindex import Module, Package, absolute_source, bind_imports

__all__ = ["Covered", "Registered", "Registry", "REGISTRIES", "code_version", "reach", "SCHEME"]

#: the version of this derivation; a key made by another scheme is reported as such
SCHEME = 5

#: bases that call no method of their subclasses by name (a class with only these, or
#: posekit classes, as bases contributes only the methods posekit code reaches)
INERT_BASES = frozenset(
    ("ABC", "object", "NamedTuple", "Generic", "Protocol", "Exception", "ValueError")
)


@dataclass(frozen=True)
class Registry:
    """Entries code finds by name at run time, which static reach cannot follow.

    :param lookup: (module, name) of the function or table through which code finds an
        entry; reaching it reaches the entries a node names (``registered`` of :func:`reach`)
        or, when the node does not say, every entry of the registry
    :param package: where the entries are defined (a package or a module)
    :param marker: what makes a definition an entry: a class whose body assigns ``marker``
        (``family = "swap"``), or a module-level name assigned a call of ``marker``
        (``WALKER2D = register_env(...)``)
    """

    lookup: tuple[str, str]
    package: str
    marker: str


#: Every registry, by the name a node's ``registered`` uses for it. A train cell's version
#: covers the corruption families its condition names (``posekit.corruption.text.family_named``
#: finds a family by its text name in ``FAMILIES``, filled by defining a subclass of
#: ``Corruption`` with a ``family``), so a new or edited family re-keys only the cells that
#: name it; an expert's covers the learner its ``algo`` names; every node's covers the envs
#: it runs (``ENVS``, read by everything that looks an env up), so a new or edited env
#: re-keys only that env's nodes. An unregistered helper in those modules is covered only
#: where something reaches it by name.
REGISTRIES: dict[str, Registry] = {
    "families": Registry(
        ("posekit.corruption.text", "family_named"), "posekit.corruption", "family"
    ),
    "learners": Registry(("posekit.learners.base", "learner"), "posekit.learners", "algo"),
    "envs": Registry(("posekit.envs", "ENVS"), "posekit.envs", "register_env"),
}

#: registry name -> (module, name) of the entries one node uses; a registry left out: all
Registered = Mapping[str, Iterable[tuple[str, str]]]


@dataclass
class Covered:
    """What a stage's code version covers.

    :param definitions: (module, top-level name) of every definition reached
    :param methods: (module, class) -> the method names included of a class reached by name
    :param whole: (module, class) of classes included whole (a base outside posekit)
    :param modules: every module a reached definition lives in
    """

    definitions: set[tuple[str, str]] = field(default_factory=set)
    methods: dict[tuple[str, str], set[str]] = field(default_factory=dict)
    whole: set[tuple[str, str]] = field(default_factory=set)
    modules: set[str] = field(default_factory=set)
    digest: str = ""

    def covers(self, module: str, qualname: str) -> bool:
        """Whether code named ``qualname`` in ``module`` is covered (``Class.method``,
        ``function.<locals>.inner``, ``<module>``)."""
        if qualname == "<module>":
            return module in self.modules
        top, _, rest = qualname.partition(".")
        if (module, top) not in self.definitions:
            return False
        if (module, top) in self.whole or not rest or (module, top) not in self.methods:
            return True
        method = rest.split(".")[0]
        return method in self.methods[(module, top)] or method == "<locals>"


class _Walker(ast.NodeVisitor):
    """Names and attribute chains one definition uses."""

    def __init__(self) -> None:
        self.names: set[str] = set()
        self.chains: set[tuple[str, ...]] = set()
        self.attributes: set[str] = set()
        self.local_imports: list[ast.stmt] = []

    def visit_Attribute(self, node: ast.Attribute) -> None:
        self.attributes.add(node.attr)
        chain: list[str] = [node.attr]
        value = node.value
        while isinstance(value, ast.Attribute):
            self.attributes.add(value.attr)
            chain.append(value.attr)
            value = value.value
        if isinstance(value, ast.Name):
            self.chains.add((value.id, *reversed(chain)))
        else:
            self.visit(value)

    def visit_Name(self, node: ast.Name) -> None:
        self.names.add(node.id)

    def visit_Import(self, node: ast.Import) -> None:
        self.local_imports.append(node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        self.local_imports.append(node)


class _Memo:
    """What one parsed :class:`Package` gives every walk alike, computed once per part: the
    names each AST node uses and each part's placeless dump (by the tags it asked for)."""

    def __init__(self) -> None:
        #: id(node) -> (node, what it uses); the node is held so that its id stays its own
        self.walked: dict[int, tuple[ast.AST, _Walker]] = {}
        #: id(node) -> (node, the (module, name) pairs its dump tagged or not, {tags: dump})
        self.dumps: dict[int, tuple[ast.AST, tuple[tuple[str, str], ...], dict[tuple, str]]] = {}
        #: (module, name, index) -> the header-only copy of a class
        self.shells: dict[tuple[str, str, int], ast.ClassDef] = {}

    def walk(self, node: ast.AST) -> _Walker:
        found = self.walked.get(id(node))
        if found is None:
            walker = _Walker()
            walker.visit(node)
            found = self.walked[id(node)] = (node, walker)
        return found[1]


def _is_method(stmt: ast.stmt) -> TypeGuard[ast.FunctionDef | ast.AsyncFunctionDef]:
    return isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef)


def _base_name(node: ast.expr) -> str | None:
    """The last name of a base class expression (``abc.ABC`` -> ``ABC``)."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def _registers(stmt: ast.stmt, marker: str) -> bool:
    """Whether ``stmt`` defines a registry entry marked by ``marker`` (:class:`Registry`)."""
    if isinstance(stmt, ast.ClassDef):
        return any(
            isinstance(t, ast.Name) and t.id == marker
            for s in stmt.body
            if isinstance(s, ast.Assign | ast.AnnAssign)
            for t in (s.targets if isinstance(s, ast.Assign) else [s.target])
        )
    value = stmt.value if isinstance(stmt, ast.Assign | ast.AnnAssign) else None
    return isinstance(value, ast.Call) and _base_name(value.func) == marker


class _Reach:
    def __init__(self, package: Package, memo: _Memo, registered: Registered | None = None) -> None:
        unknown = sorted(set(registered or {}) - set(REGISTRIES))
        if unknown:
            raise ValueError(f"no registry named {unknown}; the registries are {list(REGISTRIES)}")
        self.package, self.memo = package, memo
        self.registered = {
            registry: sorted(set(entries)) for registry, entries in (registered or {}).items()
        }
        self.lookups = {r.lookup: name for name, r in REGISTRIES.items()}
        self.covered = Covered()
        self.attributes: set[str] = set()
        self.by_name: dict[tuple[str, str], ast.ClassDef] = {}
        self.queue: list[tuple[str, ast.AST]] = []
        #: label -> (module, node) of every part hashed; a label starts ``module:name``
        self.parts: dict[str, tuple[str, ast.AST]] = {}

    # -- entering definitions --------------------------------------------------------------
    def add_definition(self, module: str, name: str) -> None:
        if (module, name) in self.covered.definitions:
            return
        self.covered.definitions.add((module, name))
        self.touch(module)
        for index, stmt in enumerate(self.package.modules[module].defs[name]):
            if isinstance(stmt, ast.ClassDef) and not self._external(module, stmt):
                self.by_name[(module, name)] = stmt
                self.covered.methods[(module, name)] = set()
                header = [s for s in stmt.body if not _is_method(s)]
                for part in (*stmt.bases, *stmt.keywords, *stmt.decorator_list, *header):
                    self.queue.append((module, part))
                shell = self.memo.shells.get((module, name, index))
                if shell is None:
                    shell = self.memo.shells[(module, name, index)] = ast.ClassDef(
                        name=stmt.name,
                        bases=stmt.bases,
                        keywords=stmt.keywords,
                        body=header,
                        decorator_list=stmt.decorator_list,
                    )
                self.parts[f"{module}:{name}:header"] = (module, shell)
                self.add_methods(module, name)
            else:
                if isinstance(stmt, ast.ClassDef):
                    self.covered.whole.add((module, name))
                self.enqueue(module, f"{module}:{name}:{index}", stmt)
        registry = self.lookups.get((module, name))
        if registry is not None:
            named = self.registered.get(registry)
            if named is None:
                self.add_registered(REGISTRIES[registry])
            else:
                for definition in named:
                    self.add_definition(*definition)

    def touch(self, module: str) -> None:
        """A module whose code runs: what it runs on import, and its module-level dunder
        functions (``__getattr__`` of a lazy package), which Python calls implicitly."""
        if module in self.covered.modules:
            return
        self.covered.modules.add(module)
        mod = self.package.modules[module]
        for stmt in mod.other:
            self.enqueue(module, f"{module}:<module>:{ast.dump(stmt)}", stmt)
        for name, stmts in mod.defs.items():
            dunder = name.startswith("__") and name.endswith("__")
            if dunder and any(_is_method(s) for s in stmts):
                self.add_definition(module, name)

    def enqueue(self, module: str, label: str, node: ast.AST) -> None:
        self.parts[label] = (module, node)
        self.queue.append((module, node))

    def add_methods(self, module: str, name: str) -> None:
        stmt, included = self.by_name[(module, name)], self.covered.methods[(module, name)]
        for method in stmt.body:
            if not _is_method(method) or method.name in included:
                continue
            mname = method.name
            if (mname.startswith("__") and mname.endswith("__")) or mname in self.attributes:
                included.add(mname)
                self.enqueue(module, f"{module}:{name}.{mname}", method)

    def add_registered(self, registry: Registry) -> None:
        package, marker = registry.package, registry.marker
        for mod_name, mod in self.package.modules.items():
            if mod_name != package and not mod_name.startswith(package + "."):
                continue
            for name, stmts in mod.defs.items():
                if any(_registers(stmt, marker) for stmt in stmts):
                    self.add_definition(mod_name, name)

    def _external(self, module: str, cls: ast.ClassDef) -> bool:
        """Whether ``cls`` has, through posekit bases, a base outside posekit that is not inert."""
        for base in cls.bases:
            node = base.value if isinstance(base, ast.Subscript) else base
            target = self._resolve_expr(module, node, {})
            if target is not None and target[0] == "def":
                _, bmod, bname = target
                for stmt in self.package.modules[bmod].defs[bname]:
                    if isinstance(stmt, ast.ClassDef) and self._external(bmod, stmt):
                        return True
                continue
            if _base_name(node) not in INERT_BASES:
                return True
        return False

    # -- following names -------------------------------------------------------------------
    def _resolve_expr(
        self, module: str, node: ast.AST, local: dict[str, tuple[str, ...]]
    ) -> tuple[str, ...] | None:
        if isinstance(node, ast.Name):
            return self._resolve_name(module, node.id, local)
        if isinstance(node, ast.Attribute):
            base = self._resolve_expr(module, node.value, local)
            if base is not None and base[0] == "module":
                return self.package.resolve(base[1], node.attr)
        return None

    def _resolve_name(
        self, module: str, name: str, local: dict[str, tuple[str, ...]]
    ) -> tuple[str, ...] | None:
        if name in local:
            return self.package.follow(local[name], 0)
        return self.package.resolve(module, name)

    def _use(self, target: tuple[str, ...] | None) -> None:
        if target is None:
            return
        if target[0] == "def":
            self.add_definition(target[1], target[2])
        else:  # a module used as a value: everything it defines may be used
            self.touch(target[1])
            for name in self.package.modules[target[1]].defs:
                self.add_definition(target[1], name)

    def run(self) -> None:
        while self.queue:
            module, node = self.queue.pop()
            walker = self.memo.walk(node)
            local: dict[str, tuple[str, ...]] = {}
            for stmt in walker.local_imports:
                bind_imports(self.package.modules[module], stmt, local)
            for name in walker.names:
                self._use(self._resolve_name(module, name, local))
            for head, *attrs in walker.chains:
                target = self._resolve_name(module, head, local)
                while attrs and target is not None and target[0] == "module":
                    self.touch(target[1])
                    target = self.package.resolve(target[1], attrs.pop(0))
                self._use(target)
            new = walker.attributes - self.attributes
            if new:
                self.attributes |= new
                for module_name, name in list(self.by_name):
                    self.add_methods(module_name, name)


def _head(label: str) -> str:
    """The top-level name a part's label is of (``module:Class.method`` -> ``Class``)."""
    return label.split(":", 1)[1].split(":", 1)[0].split(".", 1)[0]


class _Placeless:
    """A definition's AST with where things live taken out: an attribute chain through
    posekit modules (``corruption.text.parse``) becomes the name it ends at (``parse``), an
    import from posekit names ``posekit`` and the definitions it binds, never a module path;
    a name that two reached definitions share carries a tag of the definition it reaches
    (``model_state#<hash>``), so a call that moves from one to the other still changes the
    version. The definition's own tree is never changed: the rewritten one shares every
    subtree that stays as it was, and copies only the nodes above a change."""

    def __init__(
        self,
        package: Package,
        module: str,
        node: ast.AST,
        tags: dict[tuple[str, str], str],
        walker: _Walker,
    ) -> None:
        self.package, self.module, self.tags = package, module, tags
        self.node = node
        #: every (module, name) whose tag the dump looked up, tagged or not
        self.asked: set[tuple[str, str]] = set()
        self.local: dict[str, tuple[str, ...]] = {}
        for stmt in walker.local_imports:
            bind_imports(package.modules[module], stmt, self.local)

    def dump(self) -> str:
        return ast.dump(self.visit(self.node))

    def visit(self, node: ast.AST) -> ast.AST:
        method = getattr(self, f"visit_{type(node).__name__}", None)
        return self.generic_visit(node) if method is None else method(node)

    def generic_visit(self, node: ast.AST) -> ast.AST:
        """``node`` with its children rewritten: itself if none changed, else a shallow copy
        that holds the rewritten ones."""
        changed: dict[str, object] = {}
        for name, old in ast.iter_fields(node):
            if isinstance(old, list):
                new = [self.visit(x) if isinstance(x, ast.AST) else x for x in old]
                if any(a is not b for a, b in zip(new, old, strict=True)):
                    changed[name] = new
            elif isinstance(old, ast.AST):
                rewritten = self.visit(old)
                if rewritten is not old:
                    changed[name] = rewritten
        if not changed:
            return node
        out = copy.copy(node)
        for name, value in changed.items():
            setattr(out, name, value)
        return out

    def _resolve(self, name: str) -> tuple[str, ...] | None:
        if name in self.local:
            return self.package.follow(self.local[name], 0)
        return self.package.resolve(self.module, name)

    def _name(self, module: str, name: str) -> str:
        self.asked.add((module, name))
        tag = self.tags.get((module, name))
        return name if tag is None else f"{name}#{tag}"

    def visit_Attribute(self, node: ast.Attribute) -> ast.AST:
        chain: list[str] = []
        value: ast.expr = node
        while isinstance(value, ast.Attribute):
            chain.append(value.attr)
            value = value.value
        if isinstance(value, ast.Name):
            target = self._resolve(value.id)
            attrs = list(reversed(chain))
            if target is not None and target[0] == "module":
                while attrs and target is not None and target[0] == "module":
                    target = self.package.resolve(target[1], attrs.pop(0))
                if target is not None and target[0] == "def":
                    new: ast.expr = ast.Name(id=self._name(target[1], target[2]), ctx=ast.Load())
                    for attr in attrs:
                        new = ast.Attribute(value=new, attr=attr, ctx=ast.Load())
                    return ast.copy_location(new, node)
        return self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> ast.AST:
        kept = [a for a in node.names if a.name.split(".")[0] != "posekit"]
        placed = [a for a in node.names if a.name.split(".")[0] == "posekit"]
        names = kept + [ast.alias(name="posekit", asname=None) for _ in placed[:1]]
        return ast.copy_location(ast.Import(names=names), node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> ast.AST:
        source = absolute_source(self.package.modules[self.module], node)
        if source.split(".")[0] != "posekit":
            return node
        names = []
        for alias in node.names:
            target = self.package.follow(("from", source, alias.name), 0)
            if target is None or target[0] == "module":
                continue  # a module: its uses are rewritten to what they reach
            names.append(ast.alias(name=self._name(target[1], target[2]), asname=alias.asname))
        return ast.copy_location(ast.ImportFrom(module="posekit", names=names, level=0), node)


def _dump(
    package: Package,
    memo: _Memo,
    module: str,
    node: ast.AST,
    tags: dict[tuple[str, str], str],
) -> str:
    """``ast.dump`` of ``node`` made placeless (:class:`_Placeless`), computed once per node
    and per value of the tags its names look up."""
    found = memo.dumps.get(id(node))
    if found is not None:
        text = found[2].get(tuple(tags.get(k) for k in found[1]))
        if text is not None:
            return text
    placeless = _Placeless(package, module, node, tags, memo.walk(node))
    text = placeless.dump()
    asked = tuple(sorted(placeless.asked))
    if found is None:
        found = memo.dumps[id(node)] = (node, asked, {})
    found[2][tuple(tags.get(k) for k in asked)] = text
    return text


def reach(
    module: str,
    name: str,
    root: Path | None = None,
    *,
    registered: Registered | None = None,
) -> Covered:
    """Every posekit definition that ``module.name`` can execute, and their hash.

    :param root: the folder holding ``posekit/`` (this installation's by default)
    :param registered: per registry (:data:`REGISTRIES`), (module, name) of the entries that
        ``module.name`` finds by name when it runs, if it reaches the registry's lookup; a
        registry not given (or ``None``): every entry of it
    """
    package, memo = _parsed(_root(root))
    for registry in REGISTRIES.values():
        lookup_module, lookup = registry.lookup
        if lookup not in package.modules.get(lookup_module, Module("", False)).defs:
            raise LookupError(
                f"codeversion.REGISTRIES names {lookup_module}.{lookup}, which is not defined: "
                "a version would silently stop covering what it looks up; name the lookup "
                "function there"
            )
    walk = _Reach(package, memo, registered)
    walk.add_definition(module, name)
    walk.run()
    names = Counter(name for _, name in walk.covered.definitions)
    shared = {name for name, count in names.items() if count > 1}
    # a name that two reached definitions share is told apart by what each one is (a hash
    # of its parts with names left bare), never by its module
    contents: dict[tuple[str, str], list[str]] = {}
    for label, (where, node) in walk.parts.items():
        head = _head(label)
        if head in shared:
            contents.setdefault((where, head), []).append(_dump(package, memo, where, node, {}))
    tags = {
        key: hashlib.sha256("\n".join(sorted(texts)).encode()).hexdigest()[:12]
        for key, texts in contents.items()
    }
    hashed: dict[str, str] = {}
    for label, (where, node) in walk.parts.items():
        rest = label.split(":", 1)[1]
        text = _dump(package, memo, where, node, tags)
        if rest.startswith("<module>:"):
            hashed[f"<module>:{text}"] = ""  # a statement run on import, wherever it is
        else:
            head = _head(label)
            tag = tags.get((where, head))
            hashed[rest if tag is None else f"{head}#{tag}{rest[len(head) :]}"] = text
    digest = hashlib.sha256()
    for label in sorted(hashed):
        digest.update(label.encode())
        digest.update(hashed[label].encode())
    walk.covered.digest = digest.hexdigest()[:16]
    return walk.covered


def code_version(
    module: str,
    name: str,
    root: Path | None = None,
    *,
    registered: Registered | None = None,
) -> str:
    """The code version of the function ``module.name``: 16 hex digits (:func:`reach`)."""
    return reach(module, name, root, registered=registered).digest


def _root(root: Path | None) -> Path:
    if root is not None:
        return Path(root)
    return Path(__file__).resolve().parent.parent.parent


@lru_cache(maxsize=4)
def _parsed(root: Path) -> tuple[Package, _Memo]:
    return Package(root), _Memo()


def iter_labels(covered: Covered) -> Iterator[str]:
    """``module:name`` of every definition covered, sorted (for ``posekit show``-like output)."""
    for module, name in sorted(covered.definitions):
        yield f"{module}:{name}"
