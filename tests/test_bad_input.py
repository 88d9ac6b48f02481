"""Bad input gets a clear error: exception type AND message, never a crash deep in numpy/CasADi."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk


@pytest.fixture(scope="module")
def model():
    m = pk.ContinuousModel(lambda t, x, u, p: ca.vertcat(x[1], -p["k"] * x[0] + u[0]), states=2, inputs=1, parameters={"k": 1.0})
    return pk.discretize(m, 0.1, "rk4")


@pytest.fixture(scope="module")
def data(model):
    g = np.random.default_rng(0)
    X, U = g.uniform(-1, 1, (12, 2)), g.uniform(-1, 1, (12, 1))
    return X, U, model(X, U)


def with_value(a, value, idx=(3, 1)):
    a = np.array(a, dtype=float)
    a[idx[0], min(idx[1], a.shape[1] - 1)] = value
    return a


# ---------------------------------------------------------------- non-finite data
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["X", "U", "Y"])
def test_nonfinite_training_data(model, data, which, bad):
    X, U, Y = data
    args = {"X": X, "U": U, "Y": Y}
    args[which] = with_value(args[which], bad)
    with pytest.raises(pk.NonFiniteError, match=rf"{which}: expected finite values, got -?(nan|inf) at row 3"):
        pk.KernelEmbedding(prior=model).fit(args["X"], args["U"], args["Y"])


@pytest.mark.parametrize("which", ["X", "U"])
def test_nonfinite_query(model, data, which):
    X, U, Y = data
    emb = pk.KernelEmbedding(prior=model).fit(X, U, Y)
    q = {"X": X[:4].copy(), "U": U[:4].copy()}
    q[which][3, 0] = np.nan
    with pytest.raises(pk.NonFiniteError, match=rf"{which}: expected finite values, got nan at row 3, column 0"):
        emb.predict(q["X"], q["U"])
    with pytest.raises(pk.NonFiniteError, match=rf"{which}: expected finite values"):
        emb.expectation(lambda Yv: Yv[:, 0], q["X"], q["U"])


def test_nonfinite_model_input(model):
    with pytest.raises(pk.NonFiniteError, match="x: expected finite values, got nan at row 0, column 1"):
        model(np.array([[0.0, np.nan]]), [[0.0]])


def test_model_producing_nonfinite_output():
    step = pk.DiscreteModel.from_function(lambda x, u, p: ca.log(x), states=1, name="logstep")
    with pytest.raises(pk.NonFiniteError, match=r"logstep: the step produced non-finite values from x=\[-1.0\]"):
        step(np.array([[1.0], [-1.0]]))


# ---------------------------------------------------------------- shapes
def test_mismatched_rows(model, data):
    X, U, Y = data
    with pytest.raises(pk.ShapeError, match=r"U: expected 12 rows \(one per sample\), got shape \(11, 1\)"):
        pk.KernelEmbedding().fit(X, U[:-1], Y)
    with pytest.raises(pk.ShapeError, match=r"Y: expected 12 rows \(one per sample\), got shape \(10, 2\)"):
        pk.KernelEmbedding().fit(X, U, Y[:-2])
    emb = pk.KernelEmbedding().fit(X, U, Y)
    with pytest.raises(pk.ShapeError, match=r"U: expected 4 rows \(one per row of X\), got shape \(3, 1\)"):
        emb.predict(X[:4], U[:3])
    with pytest.raises(pk.ShapeError, match=r"u: expected 4 rows \(one per state\), got shape \(3, 1\)"):
        model(X[:4], U[:3])
    with pytest.raises(pk.ShapeError, match=r"p: expected 1 or 4 rows \(one per state\), got shape \(2, 1\)"):
        model(X[:4], U[:4], p=np.ones((2, 1)))


def test_wrong_columns_for_estimator(data):
    X, U, Y = data
    emb = pk.KernelEmbedding().fit(X, U, Y)
    with pytest.raises(pk.ShapeError, match=r"X: expected 2 columns, got shape \(4, 3\)"):
        emb.predict(np.zeros((4, 3)), U[:4])
    with pytest.raises(pk.ShapeError, match=r"U: expected 1 columns, got shape \(4, 2\)"):
        emb.predict(X[:4], np.zeros((4, 2)))
    with pytest.raises(pk.ShapeError, match=r"U: expected inputs of shape \(4, 1\), got None"):
        emb.predict(X[:4])
    with pytest.raises(pk.ShapeError, match="expected a 2-D array"):
        pk.KernelEmbedding().fit(np.zeros((3, 2, 2)), Y=np.zeros((3, 1)))


def test_wrong_columns_for_model(model, data):
    X, U, Y = data
    with pytest.raises(pk.ShapeError, match=r"x: expected 2 columns, got shape \(4, 3\)"):
        model(np.zeros((4, 3)), U[:4])
    with pytest.raises(pk.ShapeError, match=r"u: expected 1 columns, got shape \(4, 2\)"):
        model(X[:4], np.zeros((4, 2)))
    with pytest.raises(pk.ShapeError, match=r"u: expected inputs of shape \(4, 1\), got None"):
        model(X[:4])
    with pytest.raises(pk.ShapeError, match=r"p: expected 1 columns"):
        model(X[:4], U[:4], p=np.ones((4, 2)))
    # a prior model with a different state dimension than the data
    with pytest.raises(pk.ShapeError, match=r"X: expected 2 columns \(the prior's states\), got 3"):
        pk.KernelEmbedding(prior=model).fit(np.zeros((12, 3)), U, np.zeros((12, 3)))
    with pytest.raises(pk.ShapeError, match=r"U: expected 1 columns \(the prior's inputs\), got 0"):
        pk.KernelEmbedding(prior=model).fit(X, None, Y)
    with pytest.raises(pk.ShapeError, match=r"Y: expected 2 columns \(the prior predicts 2 outputs, shape \(12, 2\)\), got 3 columns"):
        pk.KernelEmbedding(prior=model).fit(X, U, np.zeros((12, 3)))


def test_rollout_input_shapes(model, data):
    X, U, Y = data
    emb = pk.KernelEmbedding().fit(X, U, Y)
    with pytest.raises(pk.ShapeError, match=r"inputs: expected shape \(n_steps, 1\)"):
        emb.rollout(X[:2], inputs=np.zeros((5, 3)))
    with pytest.raises(pk.ShapeError, match="inputs: expected an array of 1 inputs per step, got None"):
        model.rollout(X[:2], n_steps=3)


# ---------------------------------------------------------------- priors
def test_prior_wrong_shape(data):
    X, U, Y = data
    with pytest.raises(pk.ShapeError, match=r"Y: expected 3 columns \(the prior predicts 3 outputs, shape \(12, 3\)\), got 2 columns"):
        pk.KernelEmbedding(prior=lambda Xa, Ua: np.zeros((Xa.shape[0], 3))).fit(X, U, Y)
    with pytest.raises(pk.ShapeError, match=r"prior: expected predictions of shape \(12, 2\), got shape \(5,\)"):
        pk.KernelEmbedding(prior=lambda Xa, Ua: np.zeros(5)).fit(X, U, Y)


def test_prior_nonfinite(model, data):
    X, U, Y = data

    def nan_prior(Xa, Ua):
        out = np.zeros((Xa.shape[0], 2))
        out[2, 1] = np.nan
        return out

    with pytest.raises(pk.NonFiniteError, match=r"prior: returned non-finite values at row 2"):
        pk.KernelEmbedding(prior=nan_prior).fit(X, U, Y)
    # the prior is also checked at prediction time
    flag = {"bad": False}

    def sometimes(Xa, Ua):
        return np.full((Xa.shape[0], 2), np.inf if flag["bad"] else 0.0)

    emb = pk.KernelEmbedding(prior=sometimes).fit(X, U, Y)
    flag["bad"] = True
    with pytest.raises(pk.NonFiniteError, match="prior: returned non-finite values at row 0"):
        emb.predict(X[:2], U[:2])
    # a DiscreteModel prior that blows up keeps the error type
    blow = pk.DiscreteModel.from_function(lambda x, u, p: ca.vertcat(ca.log(x[0]), x[1]), states=2, inputs=1, name="blow")
    with pytest.raises(pk.NonFiniteError, match=r"prior: .*blow: the step produced non-finite values"):
        pk.KernelEmbedding(prior=blow).fit(X, U, Y)


def test_prior_bad_kind(data):
    X, U, Y = data
    with pytest.raises(TypeError, match="prior: expected None, a DiscreteModel, a casadi.Function or a callable, got str"):
        pk.KernelEmbedding(prior="damped").fit(X, U, Y)
    f4 = ca.Function("f", [ca.SX.sym("a"), ca.SX.sym("b"), ca.SX.sym("c"), ca.SX.sym("d")], [ca.SX(0)])
    with pytest.raises(TypeError, match="prior: expected a casadi.Function of"):
        pk.KernelEmbedding(prior=f4).fit(X, U, Y)


def test_prior_raising_gets_context(data):
    X, U, Y = data

    def broken(Xa, Ua):
        raise IndexError("index 5 is out of bounds")

    with pytest.raises(pk.ValidationError, match=r"prior: calling it on X of shape \(12, 2\) and U of shape \(12, 1\) failed: index 5"):
        pk.KernelEmbedding(prior=broken).fit(X, U, Y)


# ---------------------------------------------------------------- hyperparameters
@pytest.mark.parametrize("sigma", [0.0, -0.5, np.nan])
def test_nonpositive_sigma(sigma):
    with pytest.raises(pk.ValidationError, match="length_scale: expected positive finite values"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel(sigma))


@pytest.mark.parametrize("lam", [-1e-6, np.nan, np.inf, "auto"])
def test_bad_lambda(data, lam):
    X, U, Y = data
    msg = "regularization: expected a number >= 0 or 'loo', got 'auto'" if isinstance(lam, str) else "regularization: expected a non-negative finite number"
    with pytest.raises(pk.ValidationError, match=msg):
        pk.KernelEmbedding(regularization=lam).fit(X, U, Y)


def test_bad_kernel_type(data):
    X, U, Y = data
    with pytest.raises(TypeError, match="kernel: expected a pikempc Kernel, got float"):
        pk.KernelEmbedding(kernel=0.5).fit(X, U, Y)
    with pytest.raises(TypeError, match="input_kernel: expected a pikempc Kernel, got str"):
        pk.KernelEmbedding(input_kernel="rbf").fit(X, U, Y)


# ---------------------------------------------------------------- unfitted
@pytest.mark.parametrize("call", ["predict", "features", "weights", "rollout", "expectation"])
def test_unfitted(call):
    emb = pk.KernelEmbedding()
    x = np.zeros((1, 2))
    calls = {
        "predict": lambda: emb.predict(x),
        "features": lambda: emb.features(x),
        "weights": lambda: emb.weights(x),
        "rollout": lambda: emb.rollout(x, n_steps=2),
        "expectation": lambda: emb.expectation(lambda Y: Y[:, 0], x),
    }
    with pytest.raises(pk.NotFittedError, match=r"not fitted yet: call fit\(X, U, Y\) first"):
        calls[call]()


def test_missing_targets(data):
    X, U, _ = data
    with pytest.raises(TypeError, match="missing the targets Y"):
        pk.KernelEmbedding().fit(X, U)


# ---------------------------------------------------------------- costs
def test_cost_wrong_shape(data):
    X, U, Y = data
    emb = pk.KernelEmbedding().fit(X, U, Y)
    with pytest.raises(pk.ShapeError, match=r"cost: expected one value per row of Y, shape \(12,\), got shape \(12, 2\)"):
        emb.expectation(lambda Yv: Yv**2, X[:3], U[:3])
    with pytest.raises(pk.ShapeError, match=r"cost: expected one value per row of Y, shape \(12,\), got shape \(\)"):
        emb.expectation(lambda Yv: np.sum(Yv**2), X[:3], U[:3])
    with pytest.raises(TypeError, match="cost: expected a callable cost"):
        emb.expectation("quadratic", X[:3], U[:3])
    with pytest.raises(pk.NonFiniteError, match="cost: expected finite values, got NaN or inf"):
        emb.expectation(lambda Yv: np.where(Yv[:, 0] > 100, 0.0, np.inf), X[:3], U[:3])


# ---------------------------------------------------------------- singular Gram
def test_duplicated_samples_lambda_zero(data):
    X, U, Y = data
    Xd, Ud, Yd = np.vstack([X, X[:2]]), np.vstack([U, U[:2]]), np.vstack([Y, Y[:2]])
    with pytest.raises(pk.SingularGramError, match=r"regularization=0.*try regularization >= 1e-08"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel(0.5), regularization=0.0).fit(Xd, Ud, Yd)
    # and the suggested value works
    pk.KernelEmbedding(kernel=pk.GaussianKernel(0.5), regularization=1e-8).fit(Xd, Ud, Yd)


def test_near_singular_gram_small_lambda():
    X = np.linspace(0, 1, 150)[:, None]
    with pytest.raises(pk.SingularGramError, match=r"not numerically positive definite for regularization=1e-20.*try regularization >= 1e-08"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel(1.0), regularization=1e-20).fit(X, Y=np.sin(X))


def test_singular_is_not_bare_linalg_error():
    assert issubclass(pk.SingularGramError, RuntimeError) and issubclass(pk.SingularGramError, pk.PikempcError)
    assert not issubclass(pk.SingularGramError, np.linalg.LinAlgError)


# ---------------------------------------------------------------- keyword arguments / parameters
def test_unknown_keyword_arguments(model, data):
    X, U, Y = data
    with pytest.raises(TypeError, match=r"KernelEmbedding.fit\(\) got unexpected keyword argument\(s\): sample_weight"):
        pk.KernelEmbedding().fit(X, U, Y, sample_weight=np.ones(12))
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        pk.KernelEmbedding(sigma=0.5)
    emb = pk.KernelEmbedding().fit(X, U, Y)
    with pytest.raises(TypeError, match="unexpected keyword argument"):
        emb.predict(X, U, return_std=True)
    with pytest.raises(TypeError, match=r"discretize\(\) got unexpected keyword argument\(s\): order"):
        pk.discretize(pk.ContinuousModel(lambda t, x, u, p: -x, states=1), 0.1, order=4)


def test_unknown_parameter_names(model):
    with pytest.raises(TypeError, match=r"with_parameters\(\) got unexpected keyword argument\(s\): kk; the model has parameters \['k'\]"):
        model.with_parameters(kk=2.0)
    with pytest.raises(pk.ValidationError, match=r"p: unknown parameter 'kk'; the model has parameters \['k'\]"):
        model(np.zeros((1, 2)), [[0.0]], p={"kk": 2.0})


def test_model_rhs_wrong_size():
    with pytest.raises(ValueError, match=r"rhs: expected an expression with 2 entries \(one per state\), got shape \(3, 1\)"):
        pk.ContinuousModel(lambda t, x, u, p: ca.vertcat(x, 1), states=2)
    with pytest.raises(TypeError, match="rhs: expected a callable"):
        pk.ContinuousModel("x'=-x", states=1)
    with pytest.raises(ValueError, match="states: expected unique names"):
        pk.ContinuousModel(lambda t, x, u, p: x, states=["a", "a"])


def test_scalar_state_1d_arrays():
    # for a scalar state, a 1-D array is a batch of samples both in fit and in predict/step
    step = pk.DiscreteModel.from_function(lambda x, u, p: 0.5 * x, states=1)
    x = np.linspace(-1, 1, 7)
    np.testing.assert_allclose(step(x), 0.5 * x[:, None])
    emb = pk.KernelEmbedding(prior=step, kernel=pk.GaussianKernel(0.5)).fit(x, Y=0.5 * x)
    np.testing.assert_allclose(emb.predict(x), 0.5 * x[:, None], atol=1e-12)
