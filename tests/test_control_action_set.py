"""Action-set controller: argmin vs LP, simplex weights, constraints, quadratic fast path, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control import (
    INFEASIBLE,
    OPTIMAL,
    ActionLP,
    EmbeddedActionValues,
    ModelActionValues,
    QuadraticActionValues,
)
from tests.conftest import product_rbf

COST = pk.TrackingCost([0, 1])


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(150, rng=7)


@pytest.fixture(scope="module")
def actions():
    return uc.action_set((4, 7))


@pytest.fixture(scope="module")
def pike(data):
    return pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)


@pytest.fixture(scope="module")
def data_driven(data):
    return pk.KernelEmbedding(kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)


def _queries(n=6, seed=0):
    gen = np.random.default_rng(seed)
    X = pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, n, gen)
    Z = gen.uniform(-1.5, 1.5, size=(n, 2))
    return X, Z


def tracking(Y, z):
    return np.sum((Y[:, :2] - z) ** 2, axis=1)


@pytest.mark.parametrize("which", ["pike", "data_driven"])
def test_quadratic_fast_path_equals_generic_embedded_cost(which, request, actions):
    emb = request.getfixturevalue(which)
    fast = QuadraticActionValues(emb, actions, COST)
    generic = EmbeddedActionValues(emb, actions, tracking, n_reference=2)
    ec = emb.embedded_cost(COST.symbolic, n_params=2)
    X, Z = _queries()
    for x, z in zip(X, Z):
        np.testing.assert_allclose(fast.sample_weights(z), ec.weights(z), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fast.sample_weights(z), generic.sample_weights(z), rtol=1e-9, atol=1e-9)
        J = fast.values(x, z)
        np.testing.assert_allclose(J, generic.values(x, z), rtol=1e-9, atol=1e-9)
        # the core's numeric embedded expectation over every (x, a_j)
        ref = emb.expectation(lambda Y: tracking(Y, z), np.repeat(x[None], len(actions), axis=0), actions.actions)
        np.testing.assert_allclose(J, ref, rtol=1e-9, atol=1e-9)
        # and the symbolic EmbeddedCost on the same points
        np.testing.assert_allclose(J, ec(np.repeat(x[None], len(actions), axis=0), actions.actions, z), rtol=1e-9, atol=1e-9)


def test_embedded_values_match_independent_formula(data, actions):
    """Data-driven expectation c^T W K(x, a_j) with an independent kernel and dense solve."""
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.75), regularization=1e-2).fit(data.X, data.U, data.Y)
    values = QuadraticActionValues(emb, actions, COST)
    x, z = np.array([0.1, -0.3, 0.5]), np.array([0.2, 0.1])
    G = product_rbf(data.X, data.U, data.X, data.U, 0.75, 0.75)
    K = product_rbf(data.X, data.U, np.repeat(x[None], len(actions), 0), actions.actions, 0.75, 0.75)
    c = tracking(data.Y, z)
    expected = np.linalg.solve(G + 1e-2 * np.eye(len(c)), c) @ K
    np.testing.assert_allclose(values.values(x, z), expected, rtol=1e-7, atol=1e-9)


def test_perfect_prior_gives_prior_greedy(actions):
    """Data from the prior itself: c - c~ = 0, so PIKE's action costs are the prior's."""
    gen = np.random.default_rng(3)
    X = pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, 80, gen)
    U = uc.INPUT_BOX.sample(80, gen)
    prior = uc.prior_model()
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.75)).fit(X, U, prior(X, U))
    pike = pk.ActionSetController(emb, actions=actions, cost=COST)
    greedy = pk.greedy_controller(prior, actions=actions, cost=COST)
    for x, z in zip(*_queries(4, 1)):
        np.testing.assert_allclose(pike.action_costs(x, z), greedy.action_costs(x, z), atol=1e-9)
        np.testing.assert_array_equal(pike(x, 0, z), greedy(x, 0, z))


def test_model_action_values_are_cost_along_model(actions):
    model = uc.mean_model()
    values = ModelActionValues(model, actions, COST)
    x, z = np.array([0.3, 0.2, -1.0]), np.array([0.5, 0.5])
    Y = model(np.repeat(x[None], len(actions), 0), actions.actions)
    np.testing.assert_allclose(values.values(x, z), tracking(Y, z), rtol=1e-12)


@pytest.mark.parametrize("backend", ["highs", "scipy"])
def test_argmin_and_lp_agree_unconstrained(pike, actions, backend):
    fast = pk.ActionSetController(pike, actions=actions, cost=COST)
    lp = pk.ActionSetController(pike, actions=actions, cost=COST, always_lp=True, lp_backend=backend, mixed="argmax")
    for x, z in zip(*_queries(8, 2)):
        a, b = fast.step(x, 0, z), lp.step(x, 0, z)
        assert a.info.status == OPTIMAL and b.info.status == OPTIMAL
        assert b.info.cost == pytest.approx(a.info.cost, rel=1e-9, abs=1e-9)
        J = fast.action_costs(x, z)
        assert J[b.info.details["action_index"]] == pytest.approx(J.min(), abs=1e-9)
        np.testing.assert_array_equal(a.u, actions.actions[np.argmin(J)])


def _unsafe(Y):
    return Y[:, 0] > 0.25


@pytest.mark.parametrize("backend", ["highs", "scipy"])
def test_constrained_lp_is_feasible_and_on_simplex(pike, actions, backend):
    delta = 0.3
    ctrl = pk.ActionSetController(pike, actions=actions, cost=COST, constraints=[pk.chance_constraint(_unsafe, delta)], lp_backend=backend, rng=0)
    free = pk.ActionSetController(pike, actions=actions, cost=COST)
    x, z = np.array([0.2, 0.0, np.pi / 2]), np.array([0.6, 0.0])  # the target lies inside the unsafe set
    step = ctrl.step(x, 0, z)
    assert step.info.status == OPTIMAL and not step.info.fallback
    gamma = step.info.details["gamma"]
    assert gamma.shape == (len(actions),)
    assert np.all(gamma >= 0) and gamma.sum() == pytest.approx(1.0, abs=1e-12)
    assert step.info.details["constraint_values"][0] <= delta + 1e-7
    # the constraint binds: the unconstrained choice is riskier and cheaper
    P = EmbeddedActionValues(pike, actions, lambda Y, r: _unsafe(Y).astype(float), n_reference=2).values(x, z)
    j_free = free.step(x, 0, z).info.details["action_index"]
    assert P[j_free] > delta
    assert step.info.cost >= free.step(x, 0, z).info.cost - 1e-12
    # the sampled action is one with positive weight
    assert gamma[step.info.details["action_index"]] > 0


def test_infeasible_lp_is_reported_with_least_violation_fallback(pike, actions):
    g = pk.ExpectationConstraint(lambda Y, z: Y[:, 0], upper=-5.0, name="x1 below -5")  # impossible from x1 ~ 0
    ctrl = pk.ActionSetController(pike, actions=actions, cost=COST, constraints=[g])
    x, z = np.array([0.0, 0.0, np.pi / 2]), np.array([0.5, 0.5])
    step = ctrl.step(x, 0, z)
    assert step.info.status == INFEASIBLE and step.info.fallback and not step.info.success
    G = EmbeddedActionValues(pike, actions, lambda Y, r: Y[:, 0], n_reference=2).values(x, z)
    assert step.info.details["action_index"] == int(np.argmin(G))
    np.testing.assert_array_equal(step.u, actions.actions[np.argmin(G)])


def test_lp_reports_infeasible_directly():
    lp = ActionLP(3, 1)
    sol = lp.solve(np.array([1.0, 2.0, 3.0]), np.array([[1.0, 1.0, 1.0]]), np.array([0.5]))
    assert sol.status == INFEASIBLE and sol.gamma is None
    sol = lp.solve(np.array([1.0, 2.0, 3.0]), np.array([[1.0, 0.0, 0.0]]), np.array([0.25]))
    assert sol.status == OPTIMAL
    np.testing.assert_allclose(sol.gamma, [0.25, 0.75, 0.0], atol=1e-9)


# ------------------------------------------------------------------------------ bad input
def test_action_set_of_wrong_width(pike):
    with pytest.raises(pk.ShapeError, match="expected 2 columns"):
        pk.ActionSetController(pike, actions=np.zeros((5, 3)), cost=COST)


def test_empty_action_set(pike):
    with pytest.raises(pk.ShapeError, match="at least one action"):
        pk.ActionSetController(pike, actions=np.zeros((0, 2)), cost=COST)


def test_actions_outside_box(pike):
    with pytest.raises(pk.ValidationError, match="inside InputBox"):
        pk.ActionSetController(pike, actions=np.array([[0.5, 0.0], [2.0, 0.0]]), cost=COST, box=uc.INPUT_BOX)


def test_reference_of_wrong_shape(pike, actions):
    ctrl = pk.ActionSetController(pike, actions=actions, cost=COST)
    with pytest.raises(pk.ShapeError, match="reference"):
        ctrl.step(uc.X0, 0, [0.1, 0.2, 0.3])
    with pytest.raises(pk.ShapeError, match="reference"):
        ctrl.step(uc.X0, 0, None)
    with pytest.raises(pk.ShapeError, match="reference"):
        ctrl.step(uc.X0, 0, np.zeros((2, 2)))


def test_nan_state(pike, actions):
    ctrl = pk.ActionSetController(pike, actions=actions, cost=COST)
    with pytest.raises(pk.NonFiniteError, match="x: expected finite values"):
        ctrl.step([0.0, np.nan, 0.0], 0, [0.0, 0.0])
    with pytest.raises(pk.ShapeError, match="x: expected 3 columns"):
        ctrl.step([0.0, 0.0], 0, [0.0, 0.0])


def test_cost_of_wrong_shape(pike, actions):
    with pytest.raises(pk.ShapeError, match="one value per row"):
        pk.ActionSetController(pike, actions=actions, cost=lambda Y, z: Y[:, :2], n_reference=2)
    with pytest.raises(pk.ShapeError, match="one value per row"):
        pk.greedy_controller(uc.prior_model(), actions=actions, cost=lambda Y, z: np.sum(Y), n_reference=2)
    with pytest.raises(TypeError, match="cost"):
        pk.ActionSetController(pike, actions=actions, cost="not a cost")


def test_other_bad_arguments(pike, actions):
    with pytest.raises(TypeError, match="unexpected keyword"):
        pk.ActionSetController(pike, actions=actions, cost=COST, horizon=3)
    with pytest.raises(pk.ValidationError, match="mixed"):
        pk.ActionSetController(pike, actions=actions, cost=COST, mixed="mean")
    with pytest.raises(pk.ValidationError, match="delta"):
        pk.chance_constraint(_unsafe, 1.5)
    with pytest.raises(pk.ShapeError, match="indices"):
        pk.ActionSetController(pike, actions=actions, cost=pk.TrackingCost([0, 5]))
    with pytest.raises(pk.NotFittedError):
        pk.ActionSetController(pk.KernelEmbedding(), actions=actions, cost=COST)
    with pytest.raises(TypeError, match="KernelEmbedding or a DiscreteModel"):
        pk.ActionSetController(object(), actions=actions, cost=COST)
    with pytest.raises(pk.ValidationError, match="backend"):
        pk.ActionSetController(pike, actions=actions, cost=COST, always_lp=True, lp_backend="glpk")


def test_unconstrained_step_is_fast_path(pike, actions):
    ctrl = pk.ActionSetController(pike, actions=actions, cost=COST)
    assert ctrl.lp is None and not ctrl.use_lp
    step = ctrl.step(uc.X0, 0, [0.0, 0.0])
    assert step.info.success and step.info.solve_time > 0
    assert ctrl.last_info is step.info


def _counting_symbolic(model):
    """Count the traces of ``model``'s symbolic step (each build of a batched function traces it once)."""
    calls = []
    step = model.symbolic

    def counted(*args):
        calls.append(1)
        return step(*args)

    model.symbolic = counted
    return calls


def test_batched_prior_is_built_once_per_prior_and_action_set(data, actions):
    prior = uc.prior_model()
    traces = _counting_symbolic(prior)
    fits = [pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(s)).fit(data.X, data.U, data.Y) for s in (0.5, 0.75)]
    a, b = (QuadraticActionValues(e, actions, COST) for e in fits)
    x = np.array([0.1, 0.2, 0.3])
    assert a.prior_next_states(x) is not None
    n_traces = len(traces)
    # a refit, an equal (copied) action array and a new controller reuse the prior's batched functions
    QuadraticActionValues(fits[0], np.asarray(actions.actions).copy(), COST)
    pk.ActionSetController(fits[1], actions=actions, cost=COST)
    assert len(traces) == n_traces
    np.testing.assert_array_equal(a.prior_next_states(x), b.prior_next_states(x))
    np.testing.assert_allclose(a.prior_next_states(x), prior(np.repeat(x[None], len(actions), 0), actions.actions), rtol=1e-12)
    # a prior with other parameter defaults is a different model: no stale reuse
    shifted = prior.with_parameters(w1=0.5)
    c = QuadraticActionValues(pk.KernelEmbedding(prior=shifted).fit(data.X, data.U, data.Y), actions, COST)
    np.testing.assert_allclose(c.prior_next_states(x)[:, 0] - a.prior_next_states(x)[:, 0], 0.5 * uc.DT, atol=1e-12)


def test_discarded_models_are_not_kept_alive(actions):
    import gc
    import weakref

    model = uc.prior_model()
    ref = weakref.ref(model)
    ctrl = pk.greedy_controller(model, actions=actions, cost=COST)
    assert np.all(np.isfinite(ctrl.action_costs(uc.X0, np.zeros(2))))
    del ctrl, model
    gc.collect()
    assert ref() is None


@pytest.mark.slow
def test_jit_batched_prior_agrees(pike, actions):
    jit = pk.ActionSetController(pike, actions=actions, cost=COST, jit=True)
    plain = pk.ActionSetController(pike, actions=actions, cost=COST)
    for x, z in zip(*_queries(3, 9)):
        np.testing.assert_allclose(jit.action_costs(x, z), plain.action_costs(x, z), rtol=1e-12, atol=1e-12)


def test_batched_prior_cost_equals_cost_of_batched_prior(pike, actions):
    """The CasADi-side tracking cost over the actions equals the numpy cost of the prior's predictions."""
    values = QuadraticActionValues(pike, actions, COST)
    model_values = ModelActionValues(uc.prior_model(), actions, COST)
    for x, z in zip(*_queries(3, 8)):
        expected = tracking(values.prior_next_states(x), z)
        np.testing.assert_allclose(values.prior_part(x, z), expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(model_values.values(x, z), tracking(model_values.next_states(x), z), rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------------- non-finite values
def _sqrt_model():
    """``y = sqrt(x + u)``: undefined (NaN) wherever x + u < 0."""
    import casadi as ca

    return pk.DiscreteModel.from_function(lambda x, u, p: ca.sqrt(x + u), 1, 1)


SQRT_ACTIONS = np.array([[-2.0], [0.0], [1.0]])


@pytest.fixture(scope="module")
def sqrt_pike():
    gen = np.random.default_rng(5)
    X, U = gen.uniform(1.0, 2.0, (40, 1)), gen.uniform(0.0, 1.0, (40, 1))
    Y = np.sqrt(X + U) + 0.01 * gen.standard_normal((40, 1))
    return pk.KernelEmbedding(prior=_sqrt_model(), kernel=pk.GaussianKernel(0.5), regularization=1e-3).fit(X, U, Y)


def _sqrt_controllers(sqrt_pike):
    cost = pk.TrackingCost([0])
    below = pk.ExpectationConstraint(lambda Y, z: Y[:, 0], upper=10.0, name="y below 10")
    return {
        "argmin": pk.greedy_controller(_sqrt_model(), actions=SQRT_ACTIONS, cost=cost),
        "quadratic": pk.ActionSetController(sqrt_pike, actions=SQRT_ACTIONS, cost=cost),
        "generic": pk.ActionSetController(sqrt_pike, actions=SQRT_ACTIONS, cost=lambda Y, z: (Y[:, 0] - z[0]) ** 2, n_reference=1),
        "lp": pk.ActionSetController(sqrt_pike, actions=SQRT_ACTIONS, cost=cost, constraints=[below], mixed="argmax"),
        "lp_scipy": pk.ActionSetController(sqrt_pike, actions=SQRT_ACTIONS, cost=cost, always_lp=True, lp_backend="scipy", mixed="argmax"),
    }


@pytest.mark.parametrize("which", ["argmin", "quadratic", "generic", "lp", "lp_scipy"])
def test_no_finite_action_cost_is_reported_with_documented_fallback(sqrt_pike, which):
    """x = -5: the prior is NaN for every action; never 'optimal' with a NaN cost."""
    ctrl = _sqrt_controllers(sqrt_pike)[which]
    step = ctrl.step([-5.0], 0, [1.0])
    assert step.info.status == pk.control.NONFINITE == "nonfinite"
    assert step.info.fallback and not step.info.success
    assert np.isnan(step.info.cost) and np.all(np.isfinite(step.u))
    # the documented fallback: the action nearest the centroid of the action set
    assert ctrl.fallback_index == 1
    np.testing.assert_array_equal(step.u, [0.0])
    assert step.info.details["n_nonfinite"] == 3


@pytest.mark.parametrize("which", ["argmin", "quadratic", "generic", "lp", "lp_scipy"])
def test_nonfinite_actions_are_excluded_from_the_choice(sqrt_pike, which):
    """x = 1: the action u = -2 has a NaN cost; the choice is the best of the other two."""
    ctrl = _sqrt_controllers(sqrt_pike)[which]
    for z, best in ((1.4, 2), (0.9, 1)):
        J = ctrl.action_costs(np.array([1.0]), np.array([z]))
        assert np.isnan(J[0]) and np.all(np.isfinite(J[1:]))
        step = ctrl.step([1.0], 0, [z])
        assert step.info.status == OPTIMAL and not step.info.fallback
        assert step.info.details["action_index"] == best
        assert step.info.cost == pytest.approx(J[best], rel=1e-9, abs=1e-12)
        assert step.info.details["n_nonfinite"] == 1
        if "gamma" in step.info.details:
            assert step.info.details["gamma"][0] == 0.0


def test_lp_respects_allowed_actions():
    lp = ActionLP(3, 0)
    sol = lp.solve(np.array([0.0, 2.0, 1.0]), np.zeros((0, 3)), np.zeros(0), allowed=np.array([False, True, True]))
    assert sol.status == OPTIMAL
    np.testing.assert_allclose(sol.gamma, [0.0, 0.0, 1.0], atol=1e-9)


def test_action_values_with_per_dimension_scales_and_standardized_features(data, actions):
    """The embedding's own state kernel (per-dimension length scales) on standardised features."""
    emb = pk.KernelEmbedding(
        prior=uc.prior_model(), kernel=pk.GaussianKernel([0.5, 0.8, 1.2]), input_kernel=pk.GaussianKernel(0.6), standardize=True
    ).fit(data.X, data.U, data.Y)
    values = QuadraticActionValues(emb, actions, COST)
    for x, z in zip(*_queries(3, 4)):
        ref = emb.expectation(lambda Y: tracking(Y, z), np.repeat(x[None], len(actions), axis=0), actions.actions)
        np.testing.assert_allclose(values.values(x, z), ref, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------- hot path
class _Counting:
    """A cost that records the number of rows of every Y it is called on."""

    def __init__(self, function):
        self.function, self.rows = function, []

    def __call__(self, Y, z):
        self.rows.append(Y.shape[0])
        return self.function(Y, z)


def test_cost_without_reference_solves_its_weights_once(pike, actions):
    cost = _Counting(lambda Y, z: Y[:, 0] ** 2)
    values = EmbeddedActionValues(pike, actions, cost)
    assert values.n_reference == 0
    cost.rows.clear()
    X, _ = _queries(4, 3)
    J = [values.values(x, np.zeros(0)) for x in X]
    assert pike.n_samples_ not in cost.rows  # never evaluated on the samples inside a step
    ref = [pike.expectation(lambda Y: Y[:, 0] ** 2, np.repeat(x[None], len(actions), 0), actions.actions) for x in X]
    np.testing.assert_allclose(J, ref, rtol=1e-9, atol=1e-12)


def test_chance_constraint_weights_solved_once_and_gram_shared(pike, actions):
    indicator = _Counting(lambda Y, z: _unsafe(Y))
    chance = pk.chance_constraint(lambda Y: indicator(Y, None), 0.3)
    assert not chance.uses_reference
    ctrl = pk.ActionSetController(pike, actions=actions, cost=COST, constraints=[chance], rng=0)
    indicator.rows.clear()
    reference_values = EmbeddedActionValues(pike, actions, lambda Y, r: _unsafe(Y).astype(float), n_reference=2)
    for x, z in zip(*_queries(4, 5)):
        step = ctrl.step(x, 0, z)
        P = reference_values.values(x, z)
        expected = P @ step.info.details["gamma"] if step.info.success else P[step.info.details["action_index"]]
        assert step.info.details["constraint_values"][0] == pytest.approx(expected, abs=1e-9)
    assert pike.n_samples_ not in indicator.rows
    # values of another cost on the same actions share the M x P input Gram
    other = ctrl.values.for_cost(lambda Y, z: Y[:, 1], 0)
    assert other.input_gram is ctrl.values.input_gram
    x = np.array([0.1, 0.0, 0.2])
    np.testing.assert_allclose(other.values(x, np.zeros(0)), pike.expectation(lambda Y: Y[:, 1], np.repeat(x[None], len(actions), 0), actions.actions), rtol=1e-9, atol=1e-12)


def test_make_action_values_and_unshadowed_module(pike, data_driven, actions):
    import types

    import pikempc.control

    assert isinstance(pikempc.control.action_values, types.ModuleType)
    make = pikempc.control.make_action_values
    assert type(make(pike, actions=actions, cost=COST)) is QuadraticActionValues
    assert type(make(data_driven, actions=actions, cost=tracking, n_reference=2)) is EmbeddedActionValues
    assert type(make(uc.prior_model(), actions=actions, cost=COST)) is ModelActionValues
    with pytest.raises(pk.ShapeError, match="n_reference"):
        make(pike, actions=actions, cost=COST, n_reference=3)


def test_constraint_bound_and_sample_count_validation():
    with pytest.raises(pk.ValidationError, match=r"upper: expected a finite number \(the bound\), got 'abc'"):
        pk.ExpectationConstraint(lambda Y, z: Y[:, 0], upper="abc")
    with pytest.raises(pk.ValidationError, match="upper: expected a finite bound, got inf"):
        pk.ExpectationConstraint(lambda Y, z: Y[:, 0], upper=np.inf)
    with pytest.raises(pk.ValidationError, match="delta: expected a probability"):
        pk.chance_constraint(_unsafe, "x")
    with pytest.raises(pk.ValidationError, match="got '0.5'"):
        pk.ExpectationConstraint(lambda Y, z: Y[:, 0], upper="0.5")
    assert pk.ExpectationConstraint(lambda Y, z: Y[:, 0], upper=np.float32(0.5)).upper == 0.5
    with pytest.raises(pk.ValidationError, match="n: expected a non-negative integer number of samples, got -1"):
        uc.INPUT_BOX.sample(-1)
    with pytest.raises(pk.ValidationError, match="got 2.5"):
        uc.INPUT_BOX.sample(2.5)
    assert uc.INPUT_BOX.sample(0).shape == (0, 2) and uc.INPUT_BOX.sample(3.0, rng=0).shape == (3, 2)


def test_feasible_mixing_applies_only_actions_that_meet_the_constraints():
    data = uc.sample_data(150, rng=2)
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-2).fit(data.X, data.U, data.Y)
    inside = lambda Y: (np.hypot(Y[:, 0] - 0.4, Y[:, 1]) < 0.3).astype(float)  # noqa: E731
    kw = dict(actions=uc.action_set((5, 7)), cost=pk.TrackingCost([0, 1]), constraints=[pk.chance_constraint(inside, 0.3)])
    safe = pk.ActionSetController(emb, mixed="feasible", rng=0, **kw)
    mixed_steps = 0
    for x in (np.array([0.1, 0.0, 0.0]), np.array([0.15, 0.05, 0.1]), np.array([0.05, -0.05, -0.1])):
        r = np.array([0.5, 0.0])
        for _ in range(20):
            step = safe.step(x, 0, r)
            gamma = step.info.details["gamma"]
            G = safe._constraint_matrix(x, r)[0]
            mixed_steps += int(np.count_nonzero(gamma > 0) > 1)
            if np.any((gamma > 0) & (G <= 0.3)):
                assert G[step.info.details["action_index"]] <= 0.3 + 1e-12
    assert mixed_steps > 0  # the LP did mix: the rule was exercised
