"""Hardening of the embedding (issue 10): pickling, clear errors at fit, callable embeddings."""

import warnings

import numpy as np
import pytest

import pikempc as pk


def _model():
    return pk.DiscreteModel.from_function(
        lambda x, u, p: x + 0.1 * (x[::-1] * p["a"] + u[0]), 2, 1, parameters={"a": 1.0}, name="toy"
    )


@pytest.fixture
def data():
    model = _model()
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 2))
    U = rng.normal(size=(30, 1))
    Y = model(X, U) + 0.01 * rng.normal(size=(30, 2))
    return model, X, U, Y


# row 2 ------------------------------------------------------------------------------------
def test_per_dimension_length_scale_of_the_wrong_length_names_the_kernel(data):
    _, X, U, Y = data
    with pytest.raises(pk.ValidationError, match=r"kernel: GaussianKernel\(length_scale=\[0.5, 0.5, 0.5\]\) has 3 .* 2 states"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5, 0.5])).fit(X, U, Y)
    with pytest.raises(pk.ValidationError, match=r"kernel: .* 2 states"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5, 0.5])).fit(X, None, Y)
    with pytest.raises(pk.ValidationError, match=r"input_kernel: .* 1 inputs .*input_kernel defaults to kernel"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5])).fit(X, U, Y)
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5]), input_kernel=pk.GaussianKernel(1.0)).fit(X, U, Y)
    assert emb.predict(X[:2], U[:2]).shape == (2, 2)


# row 5 ------------------------------------------------------------------------------------
def test_targets_with_more_columns_than_the_prior_predicts_name_Y(data):
    model, X, U, Y = data
    Y3 = np.hstack([Y, Y[:, :1]])
    for prior in (model, lambda X, U: X):
        with pytest.raises(pk.ShapeError, match=r"^Y: expected 2 columns \(the prior predicts 2 outputs, shape \(30, 2\)\), got 3 columns: give Y one column"):
            pk.KernelEmbedding(prior=prior).fit(X, U, Y3)


# row 6 ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(length_scale_grid=[0.1, 1.0]), r"length_scale_grid: a grid is only searched with regularization='loo', got regularization=1e-06"),
        (dict(length_scales="shared"), r"length_scales: selecting length scales \('shared'\) needs regularization='loo'"),
    ],
)
def test_search_options_without_loo_are_rejected_not_ignored(data, kwargs, message):
    _, X, U, Y = data
    with pytest.raises(pk.ValidationError, match=message):
        pk.KernelEmbedding(regularization=1e-6, **kwargs).fit(X, U, Y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pk.SelectionAtGridEdgeWarning)
        pk.KernelEmbedding(regularization="loo", **kwargs).fit(X, U, Y)  # the same options with 'loo' are searched
    pk.KernelEmbedding(regularization=1e-6, length_scales="fixed").fit(X, U, Y)  # nothing to search: fine


# row 7 ------------------------------------------------------------------------------------
def test_overflowing_inputs_raise_at_fit_and_predict_never_returns_nan(data):
    _, X, U, Y = data
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning on the way
        with pytest.raises(pk.NonFiniteError, match=r"non-finite entries in the Gram matrix .*overflow.* \d\.\d+e\+160.*standardize=True"):
            pk.KernelEmbedding().fit(X * 1e160, None, Y)
        emb = pk.KernelEmbedding(standardize=True).fit(X * 1e160, None, Y)  # the suggested fix works
        assert np.all(np.isfinite(emb.predict(X[:3] * 1e160)))
        fitted = pk.KernelEmbedding().fit(X, U, Y)
        # few far queries: exact distances, features 0, the prediction is the (zero) prior
        np.testing.assert_array_equal(fitted.predict(X[:3] * 1e160, U[:3]), np.zeros((3, 2)))
        # a large batch (norm expansion) overflows: an error, never NaN
        Q = np.random.default_rng(1).normal(size=(5000, 2)) * 1e160
        with pytest.raises(pk.NonFiniteError, match=r"non-finite entries in the feature vectors K\(x, u\)"):
            fitted.predict(Q, np.zeros((5000, 1)))


# row 9 ------------------------------------------------------------------------------------
def test_a_casadi_function_of_x_u_p_is_a_prior_when_p_is_empty(data):
    model, X, U, Y = data
    with pytest.raises(TypeError, match=r"prior: a casadi.Function of \(x, u, p\) carries no default parameters, and its p has 1 entries: pass the DiscreteModel itself"):
        pk.KernelEmbedding(prior=model.function).fit(X, U, Y)
    fixed = pk.DiscreteModel.from_function(lambda x, u, p: x + 0.1 * (x[::-1] + u[0]), 2, 1)
    assert fixed.function.n_in() == 3 and fixed.function.numel_in(2) == 0
    by_function = pk.KernelEmbedding(prior=fixed.function).fit(X, U, Y)
    by_model = pk.KernelEmbedding(prior=fixed).fit(X, U, Y)
    np.testing.assert_allclose(by_function.predict(X[:5], U[:5]), by_model.predict(X[:5], U[:5]), rtol=1e-12, atol=1e-14)
    import casadi as ca

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    np.testing.assert_allclose(
        ca.evalf(ca.substitute(by_function.symbolic_mean(x, u), ca.vertcat(x, u), ca.DM([0.3, -0.2, 0.5]))).full().ravel(),
        by_model.predict([0.3, -0.2], [0.5]).ravel(), rtol=1e-12,
    )
    # Functions of (x) and (x, u) keep working
    xu = ca.Function("f", [x, u], [x + u[0]])
    np.testing.assert_allclose(pk.KernelEmbedding(prior=xu).fit(X, U, Y)._prior(X, U), X + U, rtol=1e-12)
    auto = ca.Function("g", [x], [2 * x])
    np.testing.assert_allclose(pk.KernelEmbedding(prior=auto).fit(X, None, Y)._prior(X, np.zeros((30, 0))), 2 * X)
    with pytest.raises(pk.ShapeError, match=r"^Y: expected 2 columns \(the prior predicts 2 outputs"):
        pk.KernelEmbedding(prior=fixed.function).fit(X, U, np.hstack([Y, Y[:, :1]]))


# row 16 -----------------------------------------------------------------------------------
def test_an_embedding_is_called_like_a_model(data):
    model, X, U, Y = data
    for prior in (None, model):
        emb = pk.KernelEmbedding(prior=prior).fit(X, U, Y)
        np.testing.assert_array_equal(emb(X[:4], U[:4]), emb.predict(X[:4], U[:4]))
        np.testing.assert_array_equal(emb(X[0], U[0]), emb.predict(X[0], U[0]))
    auto = pk.KernelEmbedding().fit(X, None, Y)
    np.testing.assert_array_equal(auto(X[:3]), auto.predict(X[:3]))
    with pytest.raises(pk.NotFittedError):
        pk.KernelEmbedding()(X, U)
    assert "embedding(X, U)" in pk.KernelEmbedding.__call__.__doc__


def test_readme_has_the_one_cost_convention_table():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert "**One cost convention.**" in text and text.index("**One cost convention.**") > text.index("| `simulate` →")
    assert "`embedding(X, U)` is `embedding.predict(X, U)`" in text


# row 1 ------------------------------------------------------------------------------------
def _roundtrip(obj):
    import pickle

    return pickle.loads(pickle.dumps(obj))


@pytest.mark.parametrize("kind", ["model", "function", "callable", None])
def test_a_fitted_embedding_pickles_with_bit_identical_predictions(data, kind):
    model, X, U, Y = data
    fixed = pk.DiscreteModel.from_function(lambda x, u, p: x + 0.1 * (x[::-1] + u[0]), 2, 1)
    prior = {"model": model, "function": fixed.function, "callable": _numeric_prior, None: None}[kind]
    emb = pk.KernelEmbedding(prior=prior, regularization="loo", length_scale_grid=[0.5, 1.0, 2.0]).fit(X, U, Y)
    copy = _roundtrip(emb)
    Xq, Uq = X[:7] + 0.05, U[:7]
    np.testing.assert_array_equal(copy.predict(Xq, Uq), emb.predict(Xq, Uq))
    np.testing.assert_array_equal(copy.weights(Xq, Uq), emb.weights(Xq, Uq))
    assert copy.regularization_ == emb.regularization_ and repr(copy) == repr(emb)


def _numeric_prior(X, U):
    return X + 0.1 * (X[:, ::-1] + U[:, :1])


def _same_steps(original, copy, states, reference):
    for x in states:
        a, b = original.step(x, 0, reference), copy.step(x, 0, reference)
        np.testing.assert_array_equal(b.u, a.u)
        assert b.info.status == a.info.status
        np.testing.assert_array_equal(b.info.cost, a.info.cost)


def test_controllers_and_mpc_on_a_pike_embedding_pickle_and_step_the_same(data):
    model, X, U, Y = data
    emb = pk.KernelEmbedding(prior=model).fit(X, U, Y)
    cost = pk.TrackingCost([0, 1])
    box = pk.InputBox([-1.0], [1.0])
    states = [np.array([0.3, -0.2]), np.array([0.1, 0.4]), np.array([-0.5, 0.2])]
    reference = np.array([0.2, 0.0])

    asc = pk.ActionSetController(emb, actions=np.linspace(-1, 1, 9)[:, None], cost=cost)
    _same_steps(asc, _roundtrip(asc), states, reference)

    cc = pk.ContinuousController(pk.ActionSetController(emb, actions=np.linspace(-1, 1, 5)[:, None], cost=cost), box=box)
    cc_copy = _roundtrip(cc)
    _same_steps(cc, cc_copy, states, reference)

    problem = pk.MPCProblem(emb, horizon=4, stage_cost=cost, input_box=box)
    mpc = pk.MPCController(problem)
    mpc_copy = _roundtrip(mpc)
    from_problem = pk.MPCController(_roundtrip(problem))
    horizon_reference = np.tile(reference, (4, 1))
    _same_steps(mpc, mpc_copy, states, horizon_reference)
    mpc.reset()
    _same_steps(mpc, from_problem, states, horizon_reference)


def test_a_cost_written_as_a_lambda_pickles_once_built_and_a_numeric_lambda_is_reported(data):
    import pickle

    import casadi as ca

    model, X, U, Y = data
    emb = pk.KernelEmbedding(prior=model).fit(X, U, Y)
    cost = pk.Cost(lambda y, reference: ca.sumsqr(y - reference), n_reference=2)
    asc = pk.ActionSetController(emb, actions=np.linspace(-1, 1, 9)[:, None], cost=cost)
    copy = _roundtrip(asc)  # the lambda is replaced by the CasADi Function built from it
    _same_steps(asc, copy, [np.array([0.3, -0.2]), np.array([-0.1, 0.5])], np.array([0.2, 0.0]))
    embedded = emb.embed(pk.Cost(lambda y, reference: ca.sumsqr(y), name="energy"))
    np.testing.assert_array_equal(_roundtrip(embedded)(X[:3], U[:3]), embedded(X[:3], U[:3]))
    # a numpy lambda has no CasADi form to stand in for it: pickle's own error (define it with def)
    numeric = pk.ActionSetController(emb, actions=np.linspace(-1, 1, 9)[:, None], cost=lambda Y, r: (Y**2).sum(1))
    with pytest.raises((pickle.PicklingError, AttributeError), match="lambda"):
        pickle.dumps(numeric)


def _stage(x, u, reference):
    import casadi as ca

    return ca.sumsqr(x - reference) + 0.1 * ca.sumsqr(u)


def test_an_mpc_controller_pickled_mid_run_continues_from_its_warm_start(data):
    model, X, U, Y = data
    emb = pk.KernelEmbedding(prior=model).fit(X, U, Y)
    mpc = pk.MPCController(pk.MPCProblem(emb, horizon=3, stage_cost=_stage, n_reference=2, input_box=pk.InputBox([-1.0], [1.0])))
    reference = np.zeros((3, 2))
    mpc.step([0.3, 0.1], 0, reference)
    copy = _roundtrip(mpc)
    _same_steps(mpc, copy, [np.array([0.2, 0.1]), np.array([0.1, 0.05])], reference)
