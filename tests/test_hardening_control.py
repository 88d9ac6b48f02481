"""Issue 10 hardening, control side: boxes, unbounded inputs, a NaN numeric prior, symbolic branches, plot, README."""

from __future__ import annotations

import pathlib
import re
import warnings

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.mpc import MPCController, MPCProblem

DT = 0.5


def _step(x, u, p):
    return x + DT * u


@pytest.fixture(scope="module")
def model():
    return pk.DiscreteModel.from_function(_step, states=1, inputs=1, dt=DT, name="integrator")


@pytest.fixture(scope="module")
def data():
    gen = np.random.default_rng(0)
    X, U = gen.uniform(-2.0, 2.0, (30, 1)), gen.uniform(-1.0, 1.0, (30, 1))
    return X, U, X + DT * U


@pytest.fixture(scope="module")
def emb(model, data):
    return pk.KernelEmbedding(prior=model, kernel=pk.GaussianKernel(1.0), regularization=1e-3).fit(*data)


ACTIONS = np.linspace(-1.0, 1.0, 5)[:, None]
COST = pk.TrackingCost([0])


# row 3: an InputBox as the actions is rejected with the fix
def test_actions_as_input_box_is_rejected_with_grid_hint(emb):
    with pytest.raises(TypeError, match=r"actions: expected an ActionSet or an array of shape \(P, 1\), got the continuous InputBox.*box\.grid\(counts\)"):
        pk.ActionSetController(emb, actions=pk.InputBox([-1], [1]), cost=COST)
    ctrl = pk.ActionSetController(emb, actions=pk.InputBox([-1], [1]).grid([5]), cost=COST)
    assert ctrl.n_actions == 5


# row 4: (low, high) accepted wherever a box is taken
def test_box_coerce():
    box = pk.InputBox.coerce(([-1.0], [2.0]), "box", 1)
    assert isinstance(box, pk.InputBox) and box.low.tolist() == [-1.0] and box.high.tolist() == [2.0]
    same = pk.InputBox([0], [1])
    assert pk.InputBox.coerce(same) is same and pk.InputBox.coerce(None) is None
    with pytest.raises(TypeError, match=r"box: expected an InputBox or a pair \(low, high\), got float"):
        pk.InputBox.coerce(1.0)
    with pytest.raises(TypeError, match=r"input_box: expected an InputBox or a pair \(low, high\), got tuple"):
        pk.InputBox.coerce(([0], [1], [2]), "input_box")
    with pytest.raises(pk.ShapeError, match=r"box: expected a box of 2 inputs, got InputBox\(low=\[0.0\], high=\[1.0\]\)"):
        pk.InputBox.coerce(([0], [1]), "box", 2)


def test_tuple_box_in_controllers(emb, model):
    asc = pk.ActionSetController(emb, actions=ACTIONS, cost=COST, box=([-1.0], [1.0]))
    assert isinstance(asc.source_box, pk.InputBox)
    with pytest.raises(pk.ValidationError, match=r"actions: expected every action inside InputBox"):
        pk.ActionSetController(emb, actions=ACTIONS, cost=COST, box=([-0.5], [0.5]))
    with pytest.raises(TypeError, match=r"box: expected an InputBox or a pair \(low, high\), got str"):
        pk.ActionSetController(emb, actions=ACTIONS, cost=COST, box="unit")
    ctrl = pk.ContinuousController(asc, box=([-1.0], [1.0]))
    assert isinstance(ctrl.box, pk.InputBox)
    step = ctrl.step([0.0], 0, [0.3])
    assert step.u[0] == pytest.approx(0.6, abs=1e-4)
    with pytest.raises(pk.ShapeError, match=r"box: expected a box of 1 inputs"):
        pk.ContinuousController(asc, box=([-1.0, 0.0], [1.0, 1.0]))
    with pytest.raises(TypeError, match=r"box: expected an InputBox or a pair \(low, high\), got int"):
        pk.ContinuousController(asc, box=3)
    problem = MPCProblem(model, horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x - r), n_reference=1, input_box=([-1.0], [1.0]))
    assert isinstance(problem.input_box, pk.InputBox)


# row 8: a numeric prior that is NaN at x gives status "nonfinite" with the documented fallback
def _sqrt_prior(X, U):
    with np.errstate(invalid="ignore"):
        return np.sqrt(X + U)


def test_numeric_prior_nan_gives_nonfinite_step():
    gen = np.random.default_rng(5)
    X, U = gen.uniform(1.0, 2.0, (40, 1)), gen.uniform(0.0, 1.0, (40, 1))
    Y = np.sqrt(X + U)
    emb = pk.KernelEmbedding(prior=_sqrt_prior, kernel=pk.GaussianKernel(0.5), regularization=1e-3).fit(X, U, Y)
    actions = np.array([[-2.0], [0.0], [2.0]])
    for cost, kw in ((COST, {}), (lambda Y, z: (Y[:, 0] - z[0]) ** 2, {"n_reference": 1})):
        ctrl = pk.ActionSetController(emb, actions=actions, cost=cost, **kw)
        step = ctrl.step([-5.0], 0, [1.0])
        assert step.info.status == "nonfinite" and step.info.fallback and not step.info.success
        assert np.isnan(step.info.cost) and step.info.details["n_nonfinite"] == 3
        np.testing.assert_array_equal(step.u, actions[ctrl.fallback_index])
        # x = 1: only u = -2 is undefined; the best of the others is chosen
        step = ctrl.step([1.0], 0, [1.4])
        assert step.info.status == "optimal" and step.info.details["n_nonfinite"] == 1
        assert step.info.details["action_index"] == 2
    # the fit-time check on the samples stays strict
    with pytest.raises(pk.NonFiniteError, match=r"prior: returned non-finite values at row 0"):
        pk.KernelEmbedding(prior=_sqrt_prior).fit(np.array([[-5.0], [1.0]]), np.array([[0.0], [0.0]]), np.ones((2, 1)))


# row 10: unbounded inputs
def test_input_box_accepts_infinite_bounds():
    box = pk.InputBox([-np.inf, 0.0], [np.inf, 1.0])
    assert box.contains([[1e300, 0.5]])[0] and not box.contains([[0.0, 2.0]])[0]
    with pytest.raises(pk.NonFiniteError, match=r"low: expected numbers or \+-inf, got NaN"):
        pk.InputBox([np.nan], [1.0])
    with pytest.raises(pk.ValidationError, match=r"expected low <= high in every dimension"):
        pk.InputBox([1.0], [0.0])
    with pytest.raises(pk.ValidationError, match=r"expected low < inf and high > -inf"):
        pk.InputBox([np.inf], [np.inf])
    with pytest.raises(pk.ValidationError, match=r"InputBox.grid: expected finite bounds, got dimension 0 unbounded \(low=-inf, high=inf\); pass finite low= and high= to grid"):
        box.grid([3, 3])
    with pytest.raises(pk.ValidationError, match=r"InputBox.sample: expected finite bounds, got dimension 0 unbounded"):
        box.sample(4, rng=0)
    assert box.grid([3, 2], low=[-1, 0], high=[1, 1]).n_actions == 6


def test_continuous_controller_with_one_infinite_bound(emb):
    asc = pk.ActionSetController(emb, actions=ACTIONS, cost=COST)
    ctrl = pk.ContinuousController(asc, box=pk.InputBox([-np.inf], [1.0]))
    low = ctrl.step([0.0], 0, [-1.5])  # u = -3, outside every action, allowed (no lower bound)
    assert low.info.success and low.u[0] < -1.5
    assert low.info.cost <= asc.action_costs(np.array([0.0]), np.array([-1.5])).min()
    high = ctrl.step([0.0], 0, [1.5])  # u = 3 wanted, clipped by the finite upper bound
    assert high.u[0] == pytest.approx(1.0, abs=1e-6)


def test_mpc_with_unbounded_input_box(model):
    problem = MPCProblem(
        model, horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x - r) + 1e-3 * ca.sumsqr(u), n_reference=1, input_box=([-np.inf], [np.inf])
    )
    ctrl = MPCController(problem)
    step = ctrl.step([0.0], 0, np.full((3, 1), 4.0))
    assert step.info.success and np.all(np.isfinite(step.u))
    assert step.u[0] == pytest.approx(8.0, rel=1e-2)  # one step of dt = 0.5 reaches x = 4


# row 11: a Python branch on a symbol points to casadi.if_else
def _branchy_rhs(t, x, u, p):
    if x[0] > 0:
        return ca.vertcat(-x[0] + u[0])
    return ca.vertcat(x[0] + u[0])


def test_python_branch_in_rhs_points_to_if_else():
    with pytest.raises(TypeError, match=r"rhs: it branches on a symbolic value.*casadi\.if_else.*CasADi said: .*truth value") as info:
        pk.ContinuousModel(_branchy_rhs, states=1, inputs=1)
    assert isinstance(info.value.__cause__, RuntimeError)
    with pytest.raises(TypeError, match=r"step: it branches on a symbolic value.*casadi\.if_else.*truth value"):
        pk.DiscreteModel.from_function(lambda x, u, p: _branchy_rhs(0, x, u, p), states=1, inputs=1, dt=0.1)
    # the if_else form works
    m = pk.ContinuousModel(lambda t, x, u, p: ca.if_else(x[0] > 0, -x[0], x[0]) + u[0], states=1, inputs=1)
    assert float(m.function(0, 2.0, 0.0, ca.DM.zeros(0, 1))) == -2.0


# row 12: SimulationResult.plot() has no empty-legend warning (warnings are errors in the test run)
def test_simulation_plot_has_no_legend_warning(model):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ctrl = pk.greedy_controller(model, actions=ACTIONS, cost=COST)
    res = pk.simulate(model, ctrl, [0.0], 4, reference=np.ones((4, 1)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = res.plot()
    plt.close(fig)


# row 15: the README says precisely what is bit-identical
def test_readme_states_what_is_reproducible():
    text = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()
    intro = text[text.index("Measured results"):][:3000]
    assert re.search(r"bit-identical", intro)
    assert "_s" in intro and "_ms" in intro and "load" in intro
