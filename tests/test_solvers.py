"""The solver registry: every backend builds and solves a problem with a closed-form answer,
failures become outcomes, unknown names give clear errors, options merge in a fixed order,
and no other module compares solver names or reads ``stats()``."""

from __future__ import annotations

import ast
import pathlib

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.control.solvers import (
    LP_BACKENDS,
    NLP_SOLVERS,
    WARM_START_IPOPT,
    NLPBackend,
    SolverOutcome,
    lp_backend,
    nlp_backend,
    quiet_nlp_options,
)

ROOT = pathlib.Path(pk.__file__).parent
NAMES = {"ipopt", "sqpmethod", "highs", "scipy", "qrqp"}


def _projection_nlp():
    """min (x0-1)^2 + (x1-2)^2  s.t.  x0 + x1 = p,  x1 <= 0.5 (a bound).

    With p = 1: x = (0.5, 0.5), f = 2.5; KKT grad f + lam_g (1, 1) + lam_x = 0 gives
    lam_g = 1 and lam_x = (0, 2) (positive: the upper bound of x1 is active)."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    return {"x": x, "p": p, "f": (x[0] - 1) ** 2 + (x[1] - 2) ** 2, "g": x[0] + x[1] - p}


def _rosenbrock():
    x = ca.SX.sym("x", 2)
    return {"x": x, "f": 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2}


# ---------------------------------------------------------------------------------------- NLP
@pytest.mark.parametrize("name", NLP_SOLVERS)
@pytest.mark.parametrize("purpose", ["one_step", "mpc"])
def test_nlp_backend_solves_a_closed_form_problem(name, purpose):
    backend = nlp_backend(name)
    solver = backend.build("projection", _projection_nlp(), backend.options(purpose))
    out = backend.solve(solver, x0=[0.0, 0.0], lbx=-np.inf, ubx=[np.inf, 0.5], lbg=0.0, ubg=0.0, p=1.0)
    assert isinstance(out, SolverOutcome)
    assert out.success is True and out.status == "Solve_Succeeded"
    assert isinstance(out.iterations, int) and out.iterations >= 1
    for a, n in [(out.x, 2), (out.lam_x, 2), (out.lam_g, 1), (out.f, 1)]:
        assert isinstance(a, np.ndarray) and a.shape == (n,) and a.dtype == np.float64
    np.testing.assert_allclose(out.x, [0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(out.f, [2.5], atol=1e-6)
    np.testing.assert_allclose(out.lam_g, [1.0], atol=1e-5)
    np.testing.assert_allclose(out.lam_x, [0.0, 2.0], atol=1e-5)


@pytest.mark.parametrize("name, limit", [("ipopt", {"ipopt.max_iter": 1}), ("sqpmethod", {"max_iter": 1})])
def test_iteration_limit_is_a_failed_outcome(name, limit):
    backend = nlp_backend(name)
    out = backend.solve(backend.build("rosenbrock", _rosenbrock(), backend.options("mpc", limit)), x0=[-1.2, 1.0])
    assert out.success is False and out.status == "Maximum_Iterations_Exceeded" and out.iterations == 1


class _Raising:
    def __call__(self, **kwargs):
        raise RuntimeError("plugin crashed")

    def stats(self):  # pragma: no cover - never reached
        raise AssertionError("stats read after a raise")


@pytest.mark.parametrize("name", NLP_SOLVERS)
def test_a_raising_solver_is_a_failed_outcome_without_arrays(name):
    out = nlp_backend(name).solve(_Raising(), x0=0.0)
    assert out.success is False and out.status == "exception: plugin crashed" and out.iterations == 0
    assert out.x is None and out.lam_x is None and out.lam_g is None and out.f is None


def test_build_failure_is_a_solver_error_naming_the_options():
    backend = nlp_backend("ipopt")
    opts = backend.options("mpc", {"bogus": 1})
    with pytest.raises(pk.SolverError, match=r"solver: cannot build CasADi nlpsol 'ipopt' with options \{.*'bogus': 1\}: .*bogus"):
        backend.build("bad", _rosenbrock(), opts)


def test_unknown_names_give_the_exact_errors():
    with pytest.raises(pk.ValidationError, match=r"^solver: expected one of \['ipopt', 'sqpmethod'\], got 'x'$"):
        nlp_backend("x")
    with pytest.raises(pk.ValidationError, match=r"^solver: expected one of \['ipopt', 'sqpmethod'\], got 'x'$"):
        quiet_nlp_options("x")
    with pytest.raises(pk.ValidationError, match=r"^backend: expected one of \['highs', 'scipy'\], got 'glpk'$"):
        lp_backend("glpk")
    with pytest.raises(pk.ValidationError, match=r"^backend: expected one of \['highs', 'scipy'\], got 'glpk'$"):
        pk.control.ActionLP(3, 0, "glpk")
    with pytest.raises(pk.ValidationError, match=r"^purpose: expected one of \['one_step', 'mpc'\], got 'rti'$"):
        nlp_backend("ipopt").options("rti")


def test_options_merge_user_over_tuning_over_quiet():
    backend = NLPBackend("demo", quiet={"a": "quiet", "b": "quiet", "print_time": False}, tuning={"t": {"b": "tuning", "c": "tuning"}})
    opts = backend.options("t", {"c": "user", "print_time": True})
    assert opts == {"a": "quiet", "b": "tuning", "print_time": True, "error_on_fail": False, "c": "user"}
    assert backend.options(None) == {"a": "quiet", "b": "quiet", "print_time": False, "error_on_fail": False}
    # error_on_fail is part of the quiet layer: tuning and user options may override it
    assert backend.options("t", {"error_on_fail": True})["error_on_fail"] is True


def test_the_tuned_options_are_the_documented_dicts_in_order():
    ipopt_quiet = [("ipopt.print_level", 0), ("ipopt.sb", "yes"), ("print_time", False), ("error_on_fail", False)]
    qp = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
    sqp_quiet = [("qpsol", "qrqp"), ("print_header", False), ("print_iteration", False), ("print_status", False),
                 ("print_time", False), ("qpsol_options", qp), ("error_on_fail", False)]
    jit = [("jit", True), ("compiler", "shell"), ("jit_options", {"flags": ["-O1"], "verbose": False})]
    ipopt, sqp = nlp_backend("ipopt"), nlp_backend("sqpmethod")
    assert list(ipopt.options("one_step").items()) == ipopt_quiet + [("ipopt.tol", 1e-8), ("ipopt.max_iter", 100), ("ipopt.mu_init", 1e-3)]
    assert list(ipopt.options("mpc").items()) == ipopt_quiet + [("ipopt.tol", 1e-6), ("ipopt.max_iter", 200)]
    assert list(sqp.options("one_step").items()) == sqp_quiet + [("max_iter", 50), ("convexify_strategy", "regularize")]
    assert list(sqp.options("mpc").items()) == sqp_quiet + [("max_iter", 100), ("convexify_strategy", "eigen-clip")]
    # JIT sits between quiet and tuning; a user option keeps its place when it overrides
    assert list(ipopt.options("one_step", {"ipopt.max_iter": 7}, jit=True).items()) == (
        ipopt_quiet + jit + [("ipopt.tol", 1e-8), ("ipopt.max_iter", 7), ("ipopt.mu_init", 1e-3)]
    )
    assert quiet_nlp_options("sqpmethod", {"max_iter": 3}) == dict(sqp_quiet + [("max_iter", 3)])
    # every call gets fresh dicts (JIT's nested ones too)
    a, b = ipopt.options(None, jit=True), ipopt.options(None, jit=True)
    assert a["jit_options"] is not b["jit_options"]


def test_warm_start_options_per_backend():
    assert nlp_backend("ipopt").warm_start is WARM_START_IPOPT is pk.mpc.WARM_START_IPOPT
    assert WARM_START_IPOPT == {
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_slack_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9,
        "ipopt.mu_init": 1e-6,
    }
    assert dict(nlp_backend("sqpmethod").warm_start) == {}


def test_old_names_still_answer():
    from pikempc.control.continuous import NLP_SOLVERS as continuous_solvers
    from pikempc.control.lp import LP_BACKENDS as lp_names
    from pikempc.mpc.transcription import solver_options

    assert pk.mpc.NLP_SOLVERS == continuous_solvers == NLP_SOLVERS == ("ipopt", "sqpmethod")
    assert lp_names == LP_BACKENDS == ("highs", "scipy")
    for name in NLP_SOLVERS:
        assert solver_options(name, {"x": 1}) == nlp_backend(name).options("mpc", {"x": 1})


# ----------------------------------------------------------------------------------------- LP
def _lp(name, n_ub):
    if name == "highs" and not ca.has_conic("highs"):
        pytest.skip("CasADi has no highs conic plugin here")
    return lp_backend(name)(3, 1, n_ub, label="test_lp")


@pytest.mark.parametrize("name", LP_BACKENDS)
def test_lp_backend_solves_a_closed_form_problem(name):
    """min (1, 2, 3) x on the simplex with x0 <= 0.25: x = (0.25, 0.75, 0)."""
    lp = _lp(name, 1)
    assert lp.name == name
    c, ones = np.array([1.0, 2.0, 3.0]), np.ones((1, 3))
    out = lp.solve(c, ones, np.ones(1), np.array([[1.0, 0.0, 0.0]]), np.array([0.25]))
    assert out.status == "optimal" and isinstance(out.message, str)
    np.testing.assert_allclose(out.x, [0.25, 0.75, 0.0], atol=1e-9)
    # an upper bound 0 removes the second variable
    out = lp.solve(c, ones, np.ones(1), np.array([[1.0, 0.0, 0.0]]), np.array([0.25]), ub=np.array([np.inf, 0.0, np.inf]))
    np.testing.assert_allclose(out.x, [0.25, 0.0, 0.75], atol=1e-9)
    # no inequality rows: the cheapest vertex
    out = _lp(name, 0).solve(c, ones, np.ones(1), np.zeros((0, 3)), np.zeros(0))
    np.testing.assert_allclose(out.x, [1.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("name", LP_BACKENDS)
def test_infeasible_lp_is_an_outcome(name):
    out = _lp(name, 1).solve(np.array([1.0, 2.0, 3.0]), np.ones((1, 3)), np.ones(1), np.ones((1, 3)), np.array([0.5]))
    assert out.status == "infeasible" and out.x is None and out.message


# ------------------------------------------------------------------------------ the invariant
def _offences(path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    found = []

    def named(node: ast.AST) -> bool:
        if isinstance(node, ast.Constant) and node.value in NAMES:
            return True
        return isinstance(node, (ast.Tuple, ast.List, ast.Set)) and any(named(e) for e in node.elts)

    for node in ast.walk(tree):
        if isinstance(node, ast.Compare) and any(named(n) for n in [node.left, *node.comparators]):
            found.append(f"{path.name}:{node.lineno}: compares a solver name")
        if isinstance(node, ast.Dict) and any(k is not None and named(k) for k in node.keys):
            found.append(f"{path.name}:{node.lineno}: dispatches on a solver name")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "stats":
            found.append(f"{path.name}:{node.lineno}: reads stats()")
        if isinstance(node, ast.Attribute) and node.attr in {"nlpsol", "conic"} and path.name != "solvers.py":
            found.append(f"{path.name}:{node.lineno}: builds a solver")
    return found


def test_only_the_registry_knows_solver_names_and_stats():
    files = [p for p in ROOT.rglob("*.py") if p != ROOT / "control" / "solvers.py"]
    assert len(files) > 20
    offences = [o for p in files for o in _offences(p)]
    assert offences == []
