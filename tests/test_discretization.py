"""Every discretisation method converges to the exact flow of a linear ODE (scipy expm)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

import pikempc as pk

A = np.array([[0.0, 1.0], [-2.0, -0.4]])
B = np.array([[0.0], [1.0]])
DT = 0.5


def linear_model():
    return pk.ContinuousModel(
        lambda t, x, u, p: ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u), states=2, inputs=1, name="lin"
    )


def exact_step(X, U, dt=DT):
    """Zero-order-hold flow of xdot = A x + B u over dt, via expm of the augmented matrix."""
    n, m = B.shape
    Maug = np.zeros((n + m, n + m))
    Maug[:n, :n], Maug[:n, n:] = A, B
    E = expm(Maug * dt)
    return X @ E[:n, :n].T + U @ E[:n, n:].T


@pytest.fixture(scope="module")
def points():
    g = np.random.default_rng(1)
    return g.normal(size=(6, 2)), g.normal(size=(6, 1))


def max_error(method, substeps, X, U, **kw):
    step = pk.discretize(linear_model(), DT, method=method, substeps=substeps, **kw)
    return np.max(np.abs(step(X, U) - exact_step(X, U)))


@pytest.mark.parametrize(("method", "order", "substeps"), [("euler", 1, (16, 32, 64)), ("rk4", 4, (2, 4, 8))])
def test_explicit_order(points, method, order, substeps):
    X, U = points
    errs = [max_error(method, n, X, U) for n in substeps]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - order) < 0.3), (errs, orders)
    assert errs[-1] < (1e-2 if method == "euler" else 1e-5)


@pytest.mark.parametrize(
    ("method", "options", "tol"),
    [
        ("cvodes", {"abstol": 1e-12, "reltol": 1e-12}, 1e-9),
        ("idas", {"abstol": 1e-12, "reltol": 1e-12}, 1e-9),
        ("collocation", {}, 1e-6),
    ],
)
def test_integrator_plugins_exact(points, method, options, tol):
    X, U = points
    step = pk.discretize(linear_model(), DT, method=method, integrator_options=options)
    assert step.function.name_in() == ["x", "u", "p"] and step.function.name_out() == ["x_next"]
    np.testing.assert_allclose(step(X, U), exact_step(X, U), atol=tol, rtol=0)


@pytest.mark.parametrize("method", ["euler", "rk4", "cvodes", "idas", "collocation"])
def test_autonomous_every_method(method):
    # xdot = A x (no input): x(dt) = expm(A dt) x0
    m = pk.ContinuousModel(lambda t, x, u, p: ca.mtimes(ca.DM(A), x), states=["q", "v"])
    substeps = 256 if method == "euler" else 8
    opts = {"abstol": 1e-12, "reltol": 1e-12} if method in ("cvodes", "idas") else None
    step = pk.discretize(m, DT, method=method, substeps=substeps, integrator_options=opts)
    x0 = np.array([[1.0, 0.0], [0.3, -0.7]])
    expected = x0 @ expm(A * DT).T
    tol = 5e-3 if method == "euler" else 1e-6
    np.testing.assert_allclose(step(x0), expected, atol=tol, rtol=0)
    traj = step.rollout(x0[:1], n_steps=3)
    np.testing.assert_allclose(traj[0, 3], x0[0] @ expm(A * 3 * DT).T, atol=3 * tol, rtol=0)


@pytest.mark.parametrize("method", ["euler", "rk4", "cvodes", "idas", "collocation"])
def test_time_measured_from_step_start(method):
    # xdot = t: over [0, dt] the exact increment is dt^2/2; Euler with n substeps gives h^2 n(n-1)/2.
    m = pk.ContinuousModel(lambda t, x, u, p: ca.vertcat(t), states=1)
    n = 4
    opts = {"abstol": 1e-12, "reltol": 1e-12} if method in ("cvodes", "idas") else None
    step = pk.discretize(m, DT, method=method, substeps=n, integrator_options=opts)
    got = step(np.array([[1.0]]))[0, 0]
    h = DT / n
    expected = 1.0 + (h * h * n * (n - 1) / 2 if method == "euler" else DT**2 / 2)
    assert got == pytest.approx(expected, abs=1e-8)


@pytest.mark.parametrize("method", ["rk4", "cvodes"])
def test_parameters_enter_discretised_step(method):
    m = pk.ContinuousModel(lambda t, x, u, p: ca.vertcat(-p["a"] * x[0]), states=1, parameters={"a": 1.0})
    opts = {"abstol": 1e-12, "reltol": 1e-12} if method == "cvodes" else None
    step = pk.discretize(m, DT, method=method, substeps=32, integrator_options=opts)
    x0 = np.array([[1.0], [2.0]])
    np.testing.assert_allclose(step(x0), x0 * np.exp(-DT), rtol=1e-6)
    np.testing.assert_allclose(step(x0, p={"a": 3.0}), x0 * np.exp(-3 * DT), rtol=1e-6)
    np.testing.assert_allclose(step(x0, p=np.array([[0.0], [2.0]]))[:, 0], [1.0, 2.0 * np.exp(-2 * DT)], rtol=1e-6)
    np.testing.assert_allclose(step.with_parameters(a=0.5)(x0), x0 * np.exp(-0.5 * DT), rtol=1e-6)
    np.testing.assert_allclose(pk.discretize(m.with_parameters(a=0.5), DT, method=method, substeps=32, integrator_options=opts)(x0), x0 * np.exp(-0.5 * DT), rtol=1e-6)


def test_discretize_bad_arguments():
    m = linear_model()
    with pytest.raises(ValueError, match=r"method: expected one of \['euler', 'rk4', 'cvodes', 'idas', 'collocation'\], got 'rk5'"):
        pk.discretize(m, DT, method="rk5")
    with pytest.raises(pk.ValidationError, match="dt: expected positive finite values"):
        pk.discretize(m, 0.0)
    with pytest.raises(ValueError, match="substeps: expected a positive integer, got 0"):
        pk.discretize(m, DT, substeps=0)
    with pytest.raises(TypeError, match=r"discretize\(\) got unexpected keyword argument\(s\): step"):
        pk.discretize(m, DT, step=3)
    with pytest.raises(TypeError, match="model: expected a ContinuousModel"):
        pk.discretize(lambda x: x, DT)
    with pytest.raises(pk.SolverError, match="could not build the CasADi integrator 'cvodes'"):
        pk.discretize(m, DT, method="cvodes", integrator_options={"no_such_option": 1})
