"""The one place for every embedded expectation: KernelEmbedding.embed(cost), its representation and costs.

Independent references: a dense solve of (G + lambda I) with the conftest kernel, and the
embedding's definition written out with numpy.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.embedding.representation import EmptyRepresentation, ExactRepresentation
from pikempc.tools.stage_cost import StageCost
from tests.conftest import product_rbf

LAM, ELL = 1e-3, 0.75


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(80, rng=11)


@pytest.fixture(scope="module")
def pike(data):
    return pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(ELL), regularization=LAM, form="paper").fit(data.X, data.U, data.Y)


def _dense_weights(data, values):
    G = product_rbf(data.X, data.U, data.X, data.U, ELL, ELL)
    return np.linalg.solve(G + LAM * np.eye(len(values)), values)


def _queries(n=5, seed=0):
    gen = np.random.default_rng(seed)
    return pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, n, gen), uc.INPUT_BOX.sample(n, gen), gen.uniform(-1, 1, (n, 2))


def test_embedded_cost_is_the_paper_formula(data, pike):
    """E[c] = (c(Y) - c(F~))^T W K(x, u) + c(f~(x, u)), written out with numpy."""
    cost = pk.Cost(lambda y, reference: ca.sumsqr(y[:2] - reference) + ca.sin(y[2]), n_reference=2)
    embedded = pike.embed(cost)
    prior = uc.prior_model()
    F = prior(data.X, data.U)
    X, U, R = _queries()
    for x, u, r in zip(X, U, R):
        c = lambda Y: np.sum((Y[:, :2] - r) ** 2, axis=1) + np.sin(Y[:, 2])  # noqa: E731
        a = _dense_weights(data, c(data.Y) - c(F))
        np.testing.assert_allclose(embedded.weights(r), a, rtol=1e-7, atol=1e-9)
        K = product_rbf(data.X, data.U, x[None], u[None], ELL, ELL)[:, 0]
        expected = a @ K + c(prior(x[None], u[None]))[0]
        assert embedded(x[None], u[None], r)[0] == pytest.approx(expected, rel=1e-8, abs=1e-10)
        assert float(embedded.function(x, u, r, embedded.weights(r))) == pytest.approx(expected, rel=1e-8, abs=1e-10)


def test_quadratic_basis_equals_the_generic_solve(pike):
    tracking = pk.TrackingCost([0, 1], weights=[2.0, 0.5])
    generic = pike.embed(pk.Cost(lambda y, reference: 2.0 * (y[0] - reference[0]) ** 2 + 0.5 * (y[1] - reference[1]) ** 2, n_reference=2))
    fast = pike.embed(tracking)
    assert tracking.quadratic is not None and generic.cost.quadratic is None
    for r in _queries()[2]:
        np.testing.assert_allclose(fast.weights(r), generic.weights(r), rtol=1e-9, atol=1e-10)


def test_cost_without_reference_is_solved_once(pike):
    calls = []

    def indicator(Y, reference):
        calls.append(Y.shape[0])
        return (Y[:, 0] > 0.2).astype(float)

    embedded = pike.embed(pk.NumericCost(indicator))
    calls.clear()
    first = embedded.weights()
    assert embedded.weights() is first and calls == [80, 80]  # samples and prior predictions, once


def test_over_actions_matches_numeric_values(pike):
    actions = uc.action_set((3, 5))
    for cost in (pk.TrackingCost([0, 1]), pk.Cost(lambda y, reference: ca.sumsqr(y[:2] - reference), n_reference=2)):
        embedded = pike.embed(cost)
        over = embedded.over_actions(actions.actions)
        for x, _, r in zip(*_queries(3, 4)):
            expected = embedded(np.repeat(x[None], len(actions), 0), actions.actions, r)
            np.testing.assert_allclose(over.values(x, r), expected, rtol=1e-10, atol=1e-12)
    # a second cost shares the step-invariant basis
    other = pike.embed(pk.TrackingCost([2])).over_actions(actions.actions, share=over)
    assert other.basis is over.basis


def test_numeric_and_symbolic_cost_agree_by_construction():
    cost = pk.Cost(lambda y, reference: ca.exp(y[0]) * reference[0] + y[1] ** 2, n_reference=1)
    Y = np.random.default_rng(0).normal(size=(7, 2))
    np.testing.assert_allclose(cost.values(Y, np.array([0.3])), np.exp(Y[:, 0]) * 0.3 + Y[:, 1] ** 2, rtol=1e-14)
    y = ca.SX.sym("y", 2)
    f = ca.Function("f", [y], [cost.symbolic(y, ca.DM([0.3]))])
    np.testing.assert_allclose([float(f(row)) for row in Y], cost.values(Y, np.array([0.3])), rtol=1e-14)
    assert cost.function(2).name_in() == ["y", "reference"]


def test_as_cost_conversion_rules():
    numeric = pk.tools.as_cost(lambda Y, reference: Y[:, 0], 0, numeric=True)
    assert isinstance(numeric, pk.NumericCost) and not numeric.has_symbolic
    with pytest.raises(TypeError, match="no CasADi form"):
        numeric.function(2)
    symbolic = pk.tools.as_cost(lambda y, reference: y[0], 0)
    assert type(symbolic) is pk.Cost and symbolic.has_symbolic
    tracking = pk.TrackingCost([0, 1])
    assert pk.tools.as_cost(tracking, 2, numeric=True) is tracking
    with pytest.raises(pk.ShapeError, match=r"n_reference: expected 2 \(the TrackingCost's\), got 3"):
        pk.tools.as_cost(tracking, 3)
    with pytest.raises(TypeError, match="cost: expected a TrackingCost or a callable"):
        pk.tools.as_cost("nope", numeric=True)
    with pytest.raises(pk.ValidationError, match="n_reference: expected a non-negative integer, got -1"):
        pk.Cost(lambda y, reference: y[0], n_reference=-1)
    with pytest.raises(TypeError, match="expected a pikempc Cost"):
        pk.KernelEmbedding().fit(np.zeros((2, 1)), Y=np.zeros((2, 1))).embed(lambda y, r: y[0])


def test_stage_cost_split_is_one_object():
    stage = StageCost(lambda x, u, r: ca.sumsqr(x[:2] - r) + 0.1 * ca.sumsqr(u) + 3.0, n_states=3, n_inputs=2, n_reference=2)
    assert stage.separable and stage.function.name_in() == ["x", "u", "reference"]
    x, u, r = np.array([0.1, 0.2, 0.3]), np.array([0.5, -1.0]), np.array([1.0, 2.0])
    whole = float(stage(x, u, r))
    state = stage.state_part.values(x[None], r)[0]
    assert whole == pytest.approx(state + float(stage.input_part(u, r)), rel=1e-14)
    assert float(stage.input_part(np.zeros(2), r)) == 0.0
    tracking = pk.TrackingCost([0, 1])
    assert StageCost(tracking, n_states=3, n_inputs=2).state_part is tracking
    assert not StageCost(lambda x, u, r: x[0] * u[0], n_states=3, n_inputs=2).separable


def test_representations_behind_one_seam(data):
    Z = np.hstack([data.X, data.U])
    kernel = pk.ProductKernel(pk.GaussianKernel(ELL), pk.GaussianKernel(ELL), split=3)
    exact = ExactRepresentation(kernel, Z, np.ones(5), LAM)
    assert exact.n_features == 80
    np.testing.assert_allclose(exact.features(Z[:3]), product_rbf(data.X[:3], data.U[:3], data.X, data.U, ELL, ELL), rtol=1e-12)
    values = np.random.default_rng(1).normal(size=80)
    np.testing.assert_allclose(exact.solve(values), _dense_weights(data, values), rtol=1e-7, atol=1e-9)
    z = ca.SX.sym("z", 5)
    f = ca.Function("K", [z], [exact.symbolic_features(z)])
    np.testing.assert_allclose(np.asarray(f(Z[0])).ravel(), exact.features(Z[:1])[0], rtol=1e-12, atol=1e-14)
    empty = EmptyRepresentation()
    assert empty.n_features == 0 and empty.features(Z).shape == (80, 0) and empty.solve(values).shape == (80,)
    assert empty.action_features(3, np.zeros((4, 2))).contract(np.zeros(3), np.zeros(0)).shape == (4,)


def test_no_data_embedding_is_its_prior_for_every_expectation():
    prior = uc.prior_model()
    emb = pk.KernelEmbedding(prior=prior).fit(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)))
    assert emb.n_features_ == 0
    X, U, R = _queries()
    embedded = emb.embed(pk.TrackingCost([0, 1]))
    for x, u, r in zip(X, U, R):
        expected = np.sum((prior(x[None], u[None])[0, :2] - r) ** 2)
        assert embedded(x[None], u[None], r)[0] == pytest.approx(expected, rel=1e-12)
        assert embedded.weights(r).shape == (0,)


def test_chance_constraint_is_one_concept(pike):
    """A signed distance and the equivalent numeric indicator give the same action-set LP step."""
    actions = uc.action_set((4, 7))
    by_distance = pk.ChanceConstraint(pk.disk([0.5, 0.0], 0.3), delta=0.3)
    by_indicator = pk.chance_constraint(lambda Y: np.hypot(Y[:, 0] - 0.5, Y[:, 1]) < 0.3, 0.3)
    assert by_indicator.indicator is not None and not by_indicator.uses_reference and by_indicator.upper == 0.3
    steps = []
    for chance in (by_distance, by_indicator):
        ctrl = pk.ActionSetController(pike, actions=actions, cost=pk.TrackingCost([0, 1]), constraints=[chance], mixed="argmax")
        steps.append([ctrl.step(np.array([x1, 0.0, np.pi / 2]), 0, np.array([0.6, 0.0])) for x1 in (0.0, 0.1, 0.2, 0.3)])
    assert any(s.info.success for s in steps[0])
    for a, b in zip(*steps):
        assert a.info.status == b.info.status
        np.testing.assert_allclose(a.info.details["constraint_values"], b.info.details["constraint_values"], atol=1e-9)
        np.testing.assert_array_equal(a.u, b.u)
    with pytest.raises(pk.ValidationError, match="needs a signed distance"):
        pk.MPCProblem(pike, horizon=2, stage_cost=pk.TrackingCost([0, 1]), chance_constraints=[by_indicator])
    with pytest.raises(TypeError, match="exactly one of signed_distance"):
        pk.ChanceConstraint(delta=0.1)


def test_buffered_function_equals_the_ordinary_call_and_pickles():
    import pickle

    from pikempc.base.casadi_bridge import BufferedFunction

    x, r, e = ca.SX.sym("x", 3), ca.SX.sym("r", 2), ca.SX.sym("e", 0)
    f = ca.Function("f", [x, r, e], [ca.horzcat(x[:2] * r, ca.vertcat(ca.sin(x[2]), r[0]))])
    buffered = BufferedFunction(f)
    a, b = np.array([0.1, -0.4, 0.7]), np.array([2.0, 3.0])
    np.testing.assert_array_equal(buffered(a, b, np.zeros(0)), np.asarray(f(a, b, ca.DM(0, 1))).ravel(order="F"))
    first = buffered(a, b, np.zeros(0))
    buffered(b[:1].repeat(3), b, np.zeros(0))  # a later call does not change an earlier result
    np.testing.assert_array_equal(first, np.asarray(f(a, b, ca.DM(0, 1))).ravel(order="F"))
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(buffered))(a, b, np.zeros(0)), first)
