"""A small static index of the pikempc package, built with ``ast`` (nothing is imported).

:func:`scan_package` parses every module under ``pikempc/`` once and returns one
:class:`ModuleInfo` per file with what the structural tests ask about: the intra- and
extra-package imports resolved to absolute dotted names (module level and inside functions,
relative ``from . import x`` included), attribute reads ``obj.attr``, string constants inside
``Compare`` nodes, calls by name (``x.stats()``, ``ca.nlpsol(...)``), function parameters and
``int(x) == x`` style comparisons, all with line numbers.

>>> modules = scan_package()                                   # doctest: +SKIP
>>> [i.target for i in modules["pikempc.mpc.problem"].imports]  # doctest: +SKIP
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "pikempc"


@dataclass(frozen=True)
class Import:
    """One imported module (``target``), and the names taken from it with ``from ... import``."""

    target: str  # absolute dotted module name, e.g. "pikempc.blocks.kernels" or "numpy"
    names: tuple[str, ...]  # names imported from target ("from target import a, b"); () for "import target"
    line: int
    in_function: bool  # inside a def (a lazy import)
    type_checking: bool  # under ``if TYPE_CHECKING:`` (no runtime edge)


@dataclass(frozen=True)
class AttributeRead:
    obj: str  # source text of the object, e.g. "emb" or "self.embedding"
    attr: str
    line: int


@dataclass(frozen=True)
class Call:
    func: str  # source text of the callee, e.g. "ca.nlpsol" or "solver.stats"
    name: str  # its last component: "nlpsol", "stats"
    line: int
    n_args: int


@dataclass(frozen=True)
class Located:
    """A string, a parameter name or a snippet of source at a line."""

    text: str
    line: int


@dataclass
class ModuleInfo:
    name: str  # dotted module name; a package's __init__ is the package's name
    path: Path  # relative to the repository root
    is_package: bool
    n_lines: int
    tree: ast.Module = field(repr=False)
    imports: list[Import] = field(default_factory=list)
    attribute_reads: list[AttributeRead] = field(default_factory=list)
    calls: list[Call] = field(default_factory=list)
    compare_strings: list[Located] = field(default_factory=list)  # str constants anywhere inside a Compare
    string_constants: list[Located] = field(default_factory=list)  # every str constant (docstrings included)
    parameters: list[Located] = field(default_factory=list)  # "function_name(param)" of every def / lambda
    parameter_names: list[Located] = field(default_factory=list)  # the bare parameter names
    integer_checks: list[Located] = field(default_factory=list)  # int(x) == x / int(x) != x

    @property
    def where(self) -> str:
        return self.path.as_posix()

    def at(self, line: int) -> str:
        return f"{self.where}:{line}"

    @property
    def subpackage(self) -> str:
        """The first component below ``pikempc`` ("base", "mpc", ...), or "" for ``pikempc/__init__``."""
        parts = self.name.split(".")
        return parts[1] if len(parts) > 1 else ""

    def calls_named(self, *names: str) -> list[Call]:
        return [c for c in self.calls if c.name in names]

    def internal_imports(self) -> list[Import]:
        return [i for i in self.imports if is_internal(i.target)]


def is_internal(dotted: str) -> bool:
    return dotted == PACKAGE or dotted.startswith(PACKAGE + ".")


def module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve_relative(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of ``from <level dots><target> import ...`` written in ``module``."""
    if level == 0:
        return target or ""
    package = module.split(".") if is_package else module.split(".")[:-1]
    if level - 1 > len(package):
        raise ImportError(f"{module}: relative import beyond the top-level package (level {level})")
    base = package[: len(package) - (level - 1)]
    return ".".join(base + ([target] if target else []))


class _Visitor(ast.NodeVisitor):
    def __init__(self, info: ModuleInfo, known_modules: frozenset[str]) -> None:
        self.info = info
        self.known = known_modules
        self.function_depth = 0
        self.type_checking_depth = 0
        self.function_names: list[str] = []

    # --- imports -------------------------------------------------------------------------
    def _add_import(self, target: str, names: tuple[str, ...], line: int) -> None:
        self.info.imports.append(Import(target, names, line, self.function_depth > 0, self.type_checking_depth > 0))

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add_import(alias.name, (), node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = _resolve_relative(self.info.name, self.info.is_package, node.level, node.module)
        names = tuple(a.name for a in node.names)
        # "from pkg import sub" imports the module pkg.sub when it exists: one edge per submodule,
        # and one edge to pkg itself for the plain names (or when every name is a submodule,
        # none: pkg/__init__ runs anyway, but it is no dependency of this module's code)
        plain = tuple(n for n in names if f"{base}.{n}" not in self.known)
        for n in names:
            if f"{base}.{n}" in self.known:
                self._add_import(f"{base}.{n}", (), node.lineno)
        if plain or not names:
            self._add_import(base, plain, node.lineno)

    def visit_If(self, node: ast.If) -> None:
        test = ast.unparse(node.test)
        if test in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            self.type_checking_depth += 1
            for child in node.body:
                self.visit(child)
            self.type_checking_depth -= 1
            for child in node.orelse:
                self.visit(child)
        else:
            self.generic_visit(node)

    # --- functions and parameters --------------------------------------------------------
    def _visit_function(self, node: ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda, name: str) -> None:
        args = node.args
        every = [*args.posonlyargs, *args.args, *args.kwonlyargs]
        every += [a for a in (args.vararg, args.kwarg) if a is not None]
        for a in every:
            self.info.parameters.append(Located(f"{name}({a.arg})", a.lineno))
            self.info.parameter_names.append(Located(a.arg, a.lineno))
        self.function_depth += 1
        self.function_names.append(name)
        self.generic_visit(node)
        self.function_names.pop()
        self.function_depth -= 1

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._visit_function(node, node.name)

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        self._visit_function(node, node.name)

    def visit_Lambda(self, node: ast.Lambda) -> None:
        self._visit_function(node, "lambda")

    # --- expressions ---------------------------------------------------------------------
    def visit_Attribute(self, node: ast.Attribute) -> None:
        if isinstance(node.ctx, ast.Load):
            self.info.attribute_reads.append(AttributeRead(ast.unparse(node.value), node.attr, node.lineno))
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        func = ast.unparse(node.func)
        if isinstance(node.func, ast.Attribute):
            name = node.func.attr
        elif isinstance(node.func, ast.Name):
            name = node.func.id
        else:
            name = ""
        self.info.calls.append(Call(func, name, node.lineno, len(node.args)))
        # getattr(obj, "attr") is an attribute read too
        if name == "getattr" and len(node.args) >= 2:
            key = node.args[1]
            if isinstance(key, ast.Constant) and isinstance(key.value, str):
                self.info.attribute_reads.append(AttributeRead(ast.unparse(node.args[0]), key.value, node.lineno))
        self.generic_visit(node)

    def visit_Compare(self, node: ast.Compare) -> None:
        for sub in ast.walk(node):
            if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                self.info.compare_strings.append(Located(sub.value, sub.lineno))
        operands = [node.left, *node.comparators]
        for op, left, right in zip(node.ops, operands, operands[1:]):
            if isinstance(op, (ast.Eq, ast.NotEq)) and (_is_int_of(left, right) or _is_int_of(right, left)):
                self.info.integer_checks.append(Located(ast.unparse(node), node.lineno))
        self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> None:
        if isinstance(node.value, str):
            self.info.string_constants.append(Located(node.value, node.lineno))


def _is_int_of(call: ast.AST, other: ast.AST) -> bool:
    """``call`` is ``int(e)`` (or ``round(e)``) with ``e`` the same expression as ``other``."""
    return (
        isinstance(call, ast.Call)
        and isinstance(call.func, ast.Name)
        and call.func.id in ("int", "round")
        and len(call.args) == 1
        and not call.keywords
        and ast.dump(call.args[0]) == ast.dump(other)
    )


def iter_module_paths(root: Path = ROOT) -> Iterator[Path]:
    yield from sorted((root / PACKAGE).rglob("*.py"))


@lru_cache(maxsize=None)
def scan_package(root: Path = ROOT) -> dict[str, ModuleInfo]:
    """Every module of ``pikempc`` by dotted name (``pikempc``, ``pikempc.base``, ``pikempc.base.errors``, ...)."""
    paths = list(iter_module_paths(root))
    known = frozenset(module_name(p, root) for p in paths)
    modules: dict[str, ModuleInfo] = {}
    for path in paths:
        source = path.read_text(encoding="utf-8")
        tree = ast.parse(source, filename=str(path))
        info = ModuleInfo(
            name=module_name(path, root),
            path=path.relative_to(root),
            is_package=path.name == "__init__.py",
            n_lines=len(source.splitlines()),
            tree=tree,
        )
        _Visitor(info, known).visit(tree)
        modules[info.name] = info
    return modules


def import_graph(modules: dict[str, ModuleInfo], runtime_only: bool = True) -> dict[str, dict[str, list[int]]]:
    """``graph[a][b]`` = lines of ``a`` importing module ``b`` (both in the package).

    A name imported from a package (``from ..blocks import Kernel``) is an edge to the package
    (its ``__init__``). With ``runtime_only`` the ``if TYPE_CHECKING:`` imports are left out.
    """
    graph: dict[str, dict[str, list[int]]] = {name: {} for name in modules}
    for name, info in modules.items():
        for imp in info.internal_imports():
            if runtime_only and imp.type_checking:
                continue
            target = imp.target
            while target not in modules and "." in target:  # "from pkg.mod import x" where mod is unknown
                target = target.rsplit(".", 1)[0]
            if target != name:
                graph[name].setdefault(target, []).append(imp.line)
    return graph


def strongly_connected_components(graph: dict[str, Iterable[str]]) -> list[list[str]]:
    """Tarjan's algorithm (iterative); components in no particular order, nodes sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in graph:
                    continue
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                components.append(sorted(component))
    return components
