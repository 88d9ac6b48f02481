"""The static index behind test_structure.py finds what it claims to, on a made-up package."""

from __future__ import annotations

import textwrap

from package_ast import import_graph, scan_package, strongly_connected_components

FILES = {
    "pikempc/__init__.py": "from .sub import thing\n",
    "pikempc/sub/__init__.py": "from . import a as _a\nfrom .a import thing\n",
    "pikempc/sub/a.py": """
        import numpy as np
        from ..other import helper
        from . import b

        def thing(theta, *, n=0):
            if int(n) != n or "ipopt" in ("ipopt", "x"):
                pass
            solver.stats()
            return emb.Y_ + getattr(emb, "coef_")
        """,
    "pikempc/sub/b.py": """
        def late():
            from .a import thing
            return thing
        """,
    "pikempc/other.py": "helper = lambda theta: 'theta'\n",
}


def _package(tmp_path):
    for rel, text in FILES.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    return scan_package(tmp_path)


def test_imports_are_absolute_and_cover_functions(tmp_path):
    m = _package(tmp_path)
    a = {(i.target, i.names, i.in_function) for i in m["pikempc.sub.a"].imports}
    assert a == {("numpy", (), False), ("pikempc.other", ("helper",), False), ("pikempc.sub.b", (), False)}
    b = m["pikempc.sub.b"].imports
    assert [(i.target, i.names, i.in_function, i.line) for i in b] == [("pikempc.sub.a", ("thing",), True, 2)]
    init = {(i.target, i.names) for i in m["pikempc.sub"].imports}
    assert init == {("pikempc.sub.a", ()), ("pikempc.sub.a", ("thing",))}


def test_cycles_are_found(tmp_path):
    m = _package(tmp_path)
    components = [c for c in strongly_connected_components(import_graph(m)) if len(c) > 1]
    assert components == [["pikempc.sub.a", "pikempc.sub.b"]]


def test_reads_calls_strings_parameters(tmp_path):
    a = _package(tmp_path)["pikempc.sub.a"]
    assert {(r.obj, r.attr) for r in a.attribute_reads} >= {("emb", "Y_"), ("emb", "coef_"), ("solver", "stats")}
    assert [(c.func, c.line) for c in a.calls_named("stats")] == [("solver.stats", 8)]
    assert sorted(s.text for s in a.compare_strings) == ["ipopt", "ipopt", "x"]
    assert [p.text for p in a.parameters] == ["thing(theta)", "thing(n)"]
    assert [(c.text, c.line) for c in a.integer_checks] == [("int(n) != n", 6)]
    other = _package(tmp_path)["pikempc.other"]
    assert [p.text for p in other.parameters] == ["lambda(theta)"]
    assert [s.text for s in other.string_constants] == ["theta"]
