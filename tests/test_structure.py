"""Structural invariants of the package, checked by parsing its source (see ARCHITECTURE.md).

Each test lists every offending ``file:line`` and what it found there. The static index is
built once by :func:`package_ast.scan_package` (nothing of pikempc is imported, except where a
test says so). To change a rule, edit the constants just above its test.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
from pathlib import Path

import pytest

from package_ast import ModuleInfo, ROOT, import_graph, scan_package, strongly_connected_components


@pytest.fixture(scope="module")
def modules() -> dict[str, ModuleInfo]:
    return scan_package()


def _fail(what: str, offenders: list[str]) -> None:
    if offenders:
        pytest.fail(f"{what} ({len(offenders)}):\n  " + "\n  ".join(sorted(set(offenders), key=_sort_key)), pytrace=False)


def _sort_key(line: str) -> tuple[str, int, str]:
    where = line.split(" ", 1)[0].rstrip(":")
    path, _, number = where.partition(":")
    return (path, int(number) if number.isdigit() else 0, line)


# ------------------------------------------------------------------------------------------
# 1. layers
# ------------------------------------------------------------------------------------------

#: ARCHITECTURE.md's layer table: imports may go to the same or a lower number only.
#: "" is the package's own ``pikempc/__init__.py`` (top).
LAYERS = {
    "base": 0,
    "blocks": 1,
    "tools": 2,
    "embedding": 3,
    "control": 4,
    "simulate": 5,
    "mpc": 5,
    "plotting": 6,
    "experiments": 6,  # top: running studies (ARCHITECTURE.md's "command-line entry points")
    "": 7,
}


def _subpackage(dotted: str) -> str:
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_module_has_a_layer(modules):
    """A new subpackage (or a module directly in pikempc/) must be given a layer in LAYERS."""
    _fail(
        "modules whose subpackage is not in the layer table",
        [f"{m.where}: subpackage {m.subpackage or m.name!r}" for m in modules.values() if m.subpackage not in LAYERS],
    )


def test_imports_point_down(modules):
    offenders = []
    for m in modules.values():
        here = _subpackage(m.name)
        for imp in m.internal_imports():
            there = _subpackage(imp.target)
            if here == there or here not in LAYERS:  # same subpackage; unknown layers: previous test
                continue
            if there not in LAYERS:
                offenders.append(f"{m.at(imp.line)}: imports {imp.target} (subpackage {there!r} has no layer)")
            elif LAYERS[there] > LAYERS[here] and not (imp.in_function and there == "plotting"):
                # the one sanctioned upward import: a result object's plot() hands off to plotting
                # inside the method (ARCHITECTURE convention 7), so matplotlib stays lazy
                lazy = " inside a function" if imp.in_function else ""
                offenders.append(
                    f"{m.at(imp.line)}: {here or 'pikempc'} (layer {LAYERS[here]}) imports {imp.target} "
                    f"({there or 'pikempc'}, layer {LAYERS[there]}){lazy}"
                )
    _fail("imports pointing up the layer table", offenders)


# ------------------------------------------------------------------------------------------
# 2. cycles
# ------------------------------------------------------------------------------------------


def test_no_import_cycles(modules):
    """The module import graph (module-level and function-level imports) is acyclic."""
    graph = import_graph(modules)
    offenders = []
    for component in strongly_connected_components(graph):
        if len(component) == 1 and component[0] not in graph[component[0]]:
            continue
        members = set(component)
        edges = [
            f"{modules[a].at(line)}: {a} imports {b}"
            for a in component
            for b, lines in sorted(graph[a].items())
            if b in members
            for line in lines
        ]
        offenders.append(f"cycle among {', '.join(component)}:\n    " + "\n    ".join(edges))
    _fail("import cycles", offenders)


# ------------------------------------------------------------------------------------------
# 3. embedding internals
# ------------------------------------------------------------------------------------------

#: Learned attributes of KernelEmbedding that only pikempc/embedding/ may read (consumers size
#: by the number of features and ask the embedding for weights, features, expectations).
EMBEDDING_INTERNALS = frozenset({"Y_", "prior_Y_", "Z_", "feature_scale_", "kernel_", "cholesky_", "coef_", "n_samples_"})


def test_embedding_internals_stay_inside(modules):
    offenders = [
        f"{m.at(read.line)}: reads {read.obj}.{read.attr}"
        for m in modules.values()
        if m.subpackage != "embedding"
        for read in m.attribute_reads
        if read.attr in EMBEDDING_INTERNALS
    ]
    _fail("embedding internals read outside pikempc/embedding/", offenders)


class _SolveCalled(BaseException):
    """Raised by the patched ``KernelEmbedding.solve`` (a BaseException: no fallback swallows it)."""


def _build_unicycle_embedding():
    import pikempc as pk
    from pikempc.models import unicycle as uc

    data = uc.sample_data(120, rng=3)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3)
    return emb.fit(data.X, data.U, data.Y)


def test_embedding_solve_is_not_called_outside_embedding(monkeypatch):
    """Controllers ask the embedding for weights; none calls ``KernelEmbedding.solve`` itself.

    The patched ``solve`` records and raises when its caller lives outside pikempc/embedding/
    (a call from inside the embedding, e.g. its symbolic cost, runs the original).
    """
    import casadi as ca
    import numpy as np

    import pikempc as pk
    from pikempc.models import unicycle as uc

    emb = _build_unicycle_embedding()  # fitted before patching: fit is the embedding's own business
    embedding_dir = (ROOT / "pikempc" / "embedding").resolve()
    original = getattr(pk.KernelEmbedding, "solve", None)
    calls: list[str] = []

    def patched(self, *args, **kwargs):
        caller = sys._getframe(1)
        path = Path(caller.f_code.co_filename).resolve()
        if embedding_dir in path.parents and original is not None:
            return original(self, *args, **kwargs)
        try:
            where = path.relative_to(ROOT).as_posix()
        except ValueError:
            where = str(path)
        calls.append(f"{where}:{caller.f_lineno} ({caller.f_code.co_name})")
        raise _SolveCalled(calls[-1])

    monkeypatch.setattr(pk.KernelEmbedding, "solve", patched, raising=False)

    cost = pk.TrackingCost([0, 1])
    center, radius = np.array([0.0, 0.0]), 0.3

    def inside(Y):
        return np.linalg.norm(Y[:, :2] - center, axis=1) < radius

    x0, reference = np.array([-0.8, 0.05, np.pi / 2]), np.array([0.8, 0.0])

    def action_set_controller():
        ctrl = pk.ActionSetController(emb, actions=uc.action_set((3, 5)), cost=cost, constraints=[pk.chance_constraint(inside, 0.3)])
        ctrl.step(x0, 0, reference)

    def continuous_controller():
        warm = pk.ActionSetController(emb, actions=uc.action_set((3, 5)), cost=cost)
        pk.ContinuousController(warm, box=uc.INPUT_BOX).step(x0, 0, reference)

    def mpc_controller():
        def stage(x, u, r):
            return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))

        chance = pk.ChanceConstraint(pk.disk(center, radius), delta=0.05, sharpness=20.0)
        problem = pk.MPCProblem(
            emb, horizon=3, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance], reference=reference[None]
        )
        pk.MPCController(problem).step(x0, 0)

    for name, build_and_step in [
        ("ActionSetController", action_set_controller),
        ("ContinuousController", continuous_controller),
        ("MPCController", mpc_controller),
    ]:
        before = len(calls)
        try:
            build_and_step()
        except _SolveCalled:
            pass
        calls[before:] = [f"{call}, building/stepping {name}" for call in calls[before:]]
    _fail("KernelEmbedding.solve called from outside pikempc/embedding/", calls)


# ------------------------------------------------------------------------------------------
# 4. kernels
# ------------------------------------------------------------------------------------------

KERNEL_MODULE = "pikempc.blocks.kernels"
KERNEL_NAMES = frozenset({"Kernel", "GaussianKernel", "ProductKernel"})
#: Re-exporting the kernels in the public API is not using them.
KERNEL_REEXPORTS = frozenset({"pikempc"})


def test_kernels_stay_below_embedding(modules):
    offenders = []
    for m in modules.values():
        if m.subpackage not in LAYERS or LAYERS[m.subpackage] <= LAYERS["embedding"] or m.name in KERNEL_REEXPORTS:
            continue
        for imp in m.internal_imports():
            if imp.target == KERNEL_MODULE:
                offenders.append(f"{m.at(imp.line)}: imports {imp.target}" + (f" ({', '.join(imp.names)})" if imp.names else ""))
            elif imp.target in ("pikempc", "pikempc.blocks") and KERNEL_NAMES & set(imp.names):
                offenders.append(f"{m.at(imp.line)}: imports {', '.join(sorted(KERNEL_NAMES & set(imp.names)))} from {imp.target}")
    _fail("kernel imports above pikempc/embedding/", offenders)


# ------------------------------------------------------------------------------------------
# 5. solvers
# ------------------------------------------------------------------------------------------

SOLVER_REGISTRY = "pikempc.control.solvers"
SOLVER_NAMES = frozenset({"ipopt", "sqpmethod", "highs", "scipy", "qrqp", "fatrop"})
#: Building solvers is the registry's job; transcription states the problem.
SOLVER_FACTORIES = ("nlpsol", "conic", "qpsol")
TRANSCRIPTION = "pikempc.mpc.transcription"


def test_solver_knowledge_in_registry(modules):
    offenders = []
    for m in modules.values():
        if m.name == SOLVER_REGISTRY:
            continue
        offenders += [f"{m.at(s.line)}: compares against solver name {s.text!r}" for s in m.compare_strings if s.text in SOLVER_NAMES]
        offenders += [f"{m.at(c.line)}: calls {c.func}()" for c in m.calls_named("stats")]
    if TRANSCRIPTION in modules:
        m = modules[TRANSCRIPTION]
        offenders += [f"{m.at(c.line)}: calls {c.func}() (build solvers in the registry)" for c in m.calls_named(*SOLVER_FACTORIES)]
    _fail(f"solver knowledge outside {SOLVER_REGISTRY}", offenders)


# ------------------------------------------------------------------------------------------
# 6. reference
# ------------------------------------------------------------------------------------------


def test_reference_is_called_reference(modules):
    offenders = []
    for m in modules.values():
        offenders += [f"{m.at(p.line)}: parameter {p.text}" for p in m.parameters if p.text.endswith("(theta)")]
        offenders += [f"{m.at(s.line)}: string constant 'theta'" for s in m.string_constants if s.text == "theta"]
    _fail("'theta' where the name is 'reference'", offenders)


# ------------------------------------------------------------------------------------------
# 7. keyword-only constructors (imports the package)
# ------------------------------------------------------------------------------------------

#: Dataclasses documented as positional records: their fields may be passed positionally.
POSITIONAL_RECORDS = frozenset({
    "StepInfo",
    "ControlStep",
    "MPCStepInfo",
    "TransitionData",
    "LeaveOneOutResult",
    "SimulationResult",
})

#: Public constructors allowed more than one positional parameter (default 1), by class name.
#: The exception is a mathematical pair that every user writes positionally: the bounds
#: ``InputBox(low, high)`` and the two factors ``ProductKernel(first, second, *, split)``.
POSITIONAL_PARAMETERS = {
    "InputBox": 2,
    "ProductKernel": 2,
}


def test_public_constructors_keyword_only():
    import pikempc

    offenders = []
    for name in pikempc.__all__:
        cls = getattr(pikempc, name)
        if not inspect.isclass(cls) or name in POSITIONAL_RECORDS:
            continue
        if "__init__" not in {k for c in cls.__mro__ if c.__module__.startswith("pikempc") for k in vars(c)}:
            continue  # e.g. the exceptions: the built-in's constructor
        try:
            params = list(inspect.signature(cls.__init__).parameters.values())[1:]  # drop self
        except (TypeError, ValueError):
            continue
        params = [p for p in params if p.kind is not p.VAR_KEYWORD]
        allowed = POSITIONAL_PARAMETERS.get(name, 1)
        if len(params) <= allowed:
            continue
        bad = [p.name for p in params[allowed:] if p.kind is not p.KEYWORD_ONLY]
        if bad:
            kind = "dataclass" if dataclasses.is_dataclass(cls) else "class"
            where = f"{Path(inspect.getsourcefile(cls)).resolve().relative_to(ROOT).as_posix()}:{inspect.getsourcelines(cls)[1]}"
            first = "the first" if allowed == 1 else f"the first {allowed}"
            offenders.append(
                f"{where}: {kind} {name}({', '.join(p.name for p in params)}): positional after {first}: {', '.join(bad)}"
            )
    offenders += [
        f"tests/test_structure.py: POSITIONAL_PARAMETERS names {name}, not in pikempc.__all__"
        for name in sorted(set(POSITIONAL_PARAMETERS) - set(pikempc.__all__))
    ]
    _fail("public constructors taking more than the first argument positionally", offenders)


# ------------------------------------------------------------------------------------------
# 8. module size
# ------------------------------------------------------------------------------------------

MAX_LINES = 420


def test_modules_are_small(modules):
    _fail(
        f"modules over {MAX_LINES} lines",
        [f"{m.where}:{m.n_lines}: {m.n_lines} lines" for m in modules.values() if m.n_lines > MAX_LINES],
    )


# ------------------------------------------------------------------------------------------
# 9. integer checks
# ------------------------------------------------------------------------------------------

INTEGER_HELPER = "pikempc.base.validation"


def test_integer_checks_use_as_int(modules):
    offenders = [
        f"{m.at(c.line)}: {c.text} (use base.validation.as_int)"
        for m in modules.values()
        if m.name != INTEGER_HELPER
        for c in m.integer_checks
    ]
    _fail("hand-written integer checks", offenders)
