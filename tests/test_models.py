"""Model authoring: ContinuousModel, from_expression, DiscreteModel.from_function, parameters."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk


def oscillator():
    return pk.ContinuousModel(
        lambda t, x, u, p: ca.vertcat(x[1], -p["k"] * x[0] - p["b"] * x[1] + u[0]),
        states=["q", "v"],
        inputs=["F"],
        parameters={"k": 2.0, "b": 0.3},
        name="osc",
    )


def test_continuous_model_names_and_function():
    m = oscillator()
    assert m.state_names == ("q", "v") and m.input_names == ("F",)
    assert m.parameters == {"k": 2.0, "b": 0.3} and m.n_parameters == 2
    f = m.function
    assert f.name_in() == ["t", "x", "u", "p"] and f.name_out() == ["xdot"]
    xdot = np.asarray(f(0.0, [1.0, 2.0], [0.5], [2.0, 0.3])).ravel()
    np.testing.assert_allclose(xdot, [2.0, -2.0 * 1.0 - 0.3 * 2.0 + 0.5])


def test_integer_names_and_autonomous():
    m = pk.ContinuousModel(lambda t, x, u, p: -x, states=3)
    assert m.state_names == ("x0", "x1", "x2") and m.n_inputs == 0 and m.n_parameters == 0
    np.testing.assert_allclose(np.asarray(m.function(0, [1, 2, 3], [], [])).ravel(), [-1, -2, -3])


def test_list_rhs_accepted():
    m = pk.ContinuousModel(lambda t, x, u, p: [x[1], -x[0]], states=2)
    np.testing.assert_allclose(np.asarray(m.function(0, [1, 2], [], [])).ravel(), [2, -1])


def test_continuous_with_parameters_keeps_original():
    m = oscillator()
    prior = m.with_parameters(b=0.0)
    assert prior.parameters == {"k": 2.0, "b": 0.0}
    assert m.parameters == {"k": 2.0, "b": 0.3}
    d_true = pk.discretize(m, 0.1, "rk4")
    d_prior = pk.discretize(prior, 0.1, "rk4")
    x, u = np.array([[1.0, 1.0]]), np.array([[0.0]])
    np.testing.assert_allclose(d_prior(x, u), d_true(x, u, p={"b": 0.0}), rtol=1e-14)
    assert not np.allclose(d_prior(x, u), d_true(x, u))


def test_from_expression_matches_function_model():
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 2)
    xdot = ca.vertcat(x[1], -p[0] * x[0] - p[1] * x[1] + u[0])
    m_expr = pk.ContinuousModel.from_expression(
        xdot, x, u, p, states=["q", "v"], inputs=["F"], parameters={"k": 2.0, "b": 0.3}
    )
    m_fun = oscillator()
    assert m_expr.state_names == ("q", "v") and m_expr.parameter_names == ("k", "b")
    pts = np.random.default_rng(0).normal(size=(5, 3))
    for row in pts:
        a = np.asarray(m_expr.function(0.0, row[:2], row[2:], [2.0, 0.3]))
        b = np.asarray(m_fun.function(0.0, row[:2], row[2:], [2.0, 0.3]))
        np.testing.assert_allclose(a, b, rtol=1e-14)
    d = pk.discretize(m_expr, 0.1, "rk4")
    np.testing.assert_allclose(d(pts[:, :2], pts[:, 2:]), pk.discretize(m_fun, 0.1, "rk4")(pts[:, :2], pts[:, 2:]))


def test_from_expression_autonomous_time_dependent():
    x = ca.SX.sym("x", 1)
    t = ca.SX.sym("t")
    m = pk.ContinuousModel.from_expression(t * ca.DM.ones(1), x, t=t)
    assert m.n_inputs == 0
    assert float(m.function(2.5, [0.0], [], [])) == pytest.approx(2.5)


def test_from_expression_parameter_count_checked():
    x, p = ca.SX.sym("x", 1), ca.SX.sym("p", 2)
    with pytest.raises(ValueError, match=r"parameters: expected 2 defaults \(one per entry of p\), got 1"):
        pk.ContinuousModel.from_expression(p[0] * x, x, p=p, parameters={"a": 1.0})


def test_discrete_from_function_step_and_batch():
    step = pk.DiscreteModel.from_function(
        lambda x, u, p: ca.vertcat(p["a"] * x[0] + u[0], x[0] * x[1]),
        states=["s", "r"],
        inputs=["w"],
        parameters={"a": 0.5},
        dt=0.2,
        name="toy",
    )
    assert step.dt == 0.2 and step.function.name_in() == ["x", "u", "p"] and step.function.name_out() == ["x_next"]
    X = np.array([[1.0, 2.0], [3.0, -1.0], [0.0, 4.0]])
    U = np.array([[1.0], [2.0], [3.0]])
    expected = np.column_stack([0.5 * X[:, 0] + U[:, 0], X[:, 0] * X[:, 1]])
    np.testing.assert_allclose(step(X, U), expected, rtol=1e-15)
    # per-call dict, per-row array, with_parameters
    np.testing.assert_allclose(step(X, U, p={"a": 2.0})[:, 0], 2.0 * X[:, 0] + U[:, 0])
    P = np.array([[1.0], [-1.0], [3.0]])
    np.testing.assert_allclose(step(X, U, p=P)[:, 0], P[:, 0] * X[:, 0] + U[:, 0])
    np.testing.assert_allclose(step.with_parameters(a=-2.0)(X, U)[:, 0], -2.0 * X[:, 0] + U[:, 0])
    assert step.parameters == {"a": 0.5}
    # a shared input row broadcasts
    np.testing.assert_allclose(step(X, [1.0])[:, 0], 0.5 * X[:, 0] + 1.0)
    # symbolic on SX and a single point
    x = ca.SX.sym("x", 2)
    sym = step.symbolic(x, ca.DM([1.0]))
    np.testing.assert_allclose(np.asarray(ca.Function("f", [x], [sym])([1.0, 2.0])).ravel(), [1.5, 2.0])
    np.testing.assert_allclose(step([1.0, 2.0], [1.0]), [[1.5, 2.0]])


def test_batched_step_equals_loop(rng):
    model = pk.discretize(oscillator(), 0.1, "rk4", substeps=2)
    X, U = rng.normal(size=(40, 2)), rng.normal(size=(40, 1))
    P = rng.uniform(0.5, 2, size=(40, 2))
    batch = model(X, U, p=P)
    loop = np.array([np.asarray(model.function(X[i], U[i], P[i])).ravel() for i in range(40)])
    np.testing.assert_allclose(batch, loop, rtol=1e-14, atol=1e-15)
    single = np.vstack([model(X[i : i + 1], U[i : i + 1], p=P[i : i + 1]) for i in range(40)])
    np.testing.assert_allclose(batch, single, rtol=1e-14, atol=1e-15)


def test_rollout_equals_repeated_step(rng):
    model = pk.discretize(oscillator(), 0.1, "rk4")
    x0 = rng.normal(size=(3, 2))
    useq = rng.normal(size=(5, 1))
    traj = model.rollout(x0, inputs=useq)
    assert traj.shape == (3, 6, 2)
    x = x0
    for k in range(5):
        x = model(x, np.repeat(useq[k : k + 1], 3, axis=0))
        np.testing.assert_allclose(traj[:, k + 1], x, rtol=1e-14)
    per_row = rng.normal(size=(3, 5, 1))
    traj2 = model.rollout(x0, inputs=per_row)
    np.testing.assert_allclose(traj2[1, 1], model(x0[1:2], per_row[1, 0:1])[0])


def test_autonomous_discrete_rollout():
    step = pk.DiscreteModel.from_function(lambda x, u, p: 0.5 * x, states=2)
    traj = step.rollout([[2.0, -4.0]], n_steps=3)
    np.testing.assert_allclose(traj[0], [[2, -4], [1, -2], [0.5, -1], [0.25, -0.5]])
    np.testing.assert_allclose(step(np.ones((4, 2))), 0.5 * np.ones((4, 2)))


def test_empty_batch():
    step = pk.DiscreteModel.from_function(lambda x, u, p: x + u, states=1, inputs=1)
    assert step(np.zeros((0, 1)), np.zeros((0, 1))).shape == (0, 1)


def test_sample_transitions_noise_and_seed():
    step = pk.DiscreteModel.from_function(lambda x, u, p: x + u, states=2, inputs=2)
    X = pk.uniform_box([-1, -1], [1, 1], 50, rng=3)
    np.testing.assert_array_equal(X, pk.uniform_box([-1, -1], [1, 1], 50, rng=3))
    assert np.all((X >= -1) & (X <= 1))
    U = np.ones((50, 2))
    clean = pk.sample_transitions(step, X, U)
    np.testing.assert_allclose(clean.Y, X + 1.0)
    a = pk.sample_transitions(step, X, U, noise_std=0.1, rng=7)
    b = pk.sample_transitions(step, X, U, noise_std=0.1, rng=7)
    c = pk.sample_transitions(step, X, U, noise_std=0.1, rng=8)
    np.testing.assert_array_equal(a.Y, b.Y)
    assert not np.allclose(a.Y, c.Y)
    assert 0.05 < np.std(a.Y - clean.Y) < 0.2
    assert len(a) == 50


def test_sample_transitions_per_sample_parameters():
    step = pk.DiscreteModel.from_function(lambda x, u, p: x + p["w"], states=1, parameters={"w": 0.0})
    data = pk.sample_transitions(step, np.zeros((20, 1)), parameters=lambda g, M: g.exponential(0.1, (M, 1)), rng=0)
    expected = np.random.default_rng(0).exponential(0.1, (20, 1))
    np.testing.assert_allclose(data.Y, expected)


def test_noise_std_must_be_finite_and_one_per_state():
    model = pk.DiscreteModel.from_function(lambda x, u, p: 0.5 * x, states=2)
    X = np.zeros((4, 2))
    with pytest.raises(pk.ValidationError, match="noise_std: expected non-negative values, got nan"):
        pk.sample_transitions(model, X, noise_std=float("nan"), rng=0)
    with pytest.raises(pk.ShapeError, match=r"noise_std: expected a scalar or 2 values \(one per state\), got shape \(3,\)"):
        pk.sample_transitions(model, X, noise_std=[0.1, 0.1, 0.1], rng=0)
    per_state = pk.sample_transitions(model, np.zeros((2000, 2)), noise_std=[0.0, 0.1], rng=0)
    assert per_state.Y[:, 0].std() == 0.0 and 0.09 < per_state.Y[:, 1].std() < 0.11


def test_a_discrete_model_from_an_unnamed_function_gets_the_named_signature():
    x, u, p = ca.SX.sym("a", 2), ca.SX.sym("b", 1), ca.SX.sym("c", 0)
    model = pk.DiscreteModel(ca.Function("f", [x, u, p], [2 * x + u]), signature=pk.Signature(2, inputs=1), name="double")
    assert model.function.name_in() == ["x", "u", "p"] and model.function.name_out() == ["x_next"]
    np.testing.assert_allclose(model(np.ones((2, 2)), [[1.0], [2.0]]), [[3.0, 3.0], [4.0, 4.0]])


def test_with_parameters_keeps_the_function_and_changes_only_defaults():
    m = pk.ContinuousModel(lambda t, x, u, p: -p["k"] * x, states=1, parameters={"k": 1.0})
    m2 = m.with_parameters(k=3.0)
    assert m2.function is m.function and m2.parameters == {"k": 3.0} and m.parameters == {"k": 1.0}
    assert type(m2) is pk.ContinuousModel and m2.name == m.name
