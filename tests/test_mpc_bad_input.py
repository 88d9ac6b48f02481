"""Bad input to the MPC layer raises clear errors (type and message checked)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control import TrackingCost
from pikempc.mpc import ChanceConstraint, MPCController, MPCProblem, StateConstraint, disk, state_box


def stage(x, u, r):
    return ca.sumsqr(x[:2] - r)


@pytest.fixture(scope="module")
def model():
    return uc.true_model()


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True, "5"])
def test_horizon_below_one_or_not_an_integer(model, horizon):
    with pytest.raises(pk.ValidationError, match=r"horizon: expected an integer H >= 1"):
        MPCProblem(model, horizon=horizon, stage_cost=stage, n_reference=2)


def test_reference_of_wrong_length_or_width(model):
    ctrl = MPCController(MPCProblem(model, horizon=4, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX))
    with pytest.raises(pk.ShapeError, match=r"reference: expected the next H=4 reference rows, an array of shape \(4, 2\), got shape \(3, 2\)"):
        ctrl.step(uc.X0, 0, np.zeros((3, 2)))
    with pytest.raises(pk.ShapeError, match=r"shape \(4, 2\), got shape \(4, 3\)"):
        ctrl.step(uc.X0, 0, np.zeros((4, 3)))
    with pytest.raises(pk.ShapeError, match=r"the problem stores no reference"):
        ctrl.step(uc.X0, 0)
    with pytest.raises(pk.ShapeError, match=r"reference: expected an array of shape \(n_rows, 2\)"):
        MPCProblem(model, horizon=4, stage_cost=stage, n_reference=2, reference=np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"reference"):
        ctrl.step(uc.X0, 0, np.full((4, 2), np.nan))


def test_inconsistent_bounds(model):
    with pytest.raises(pk.ValidationError, match=r"low\[0\]=1.0 > high\[0\]=0.5"):
        MPCProblem(model, horizon=3, stage_cost=stage, n_reference=2, input_box=([1.0, -1.0], [0.5, 1.0]))
    with pytest.raises(pk.ValidationError, match=r"expected low <= high, got low\[1\]=2.0 > high\[1\]=1.0"):
        state_box([0.0, 2.0, 0.0], [1.0, 1.0, 1.0])
    with pytest.raises(pk.ShapeError, match=r"input_box: expected a box of 2 inputs"):
        MPCProblem(model, horizon=3, stage_cost=stage, n_reference=2, input_box=([0.0], [1.0]))
    with pytest.raises(pk.ValidationError, match=r"input_rate: expected positive limits"):
        MPCProblem(model, horizon=3, stage_cost=stage, n_reference=2, input_rate=[0.1, -1.0])


@pytest.mark.parametrize("delta", [-0.1, 1.5, np.nan, "x"])
def test_delta_outside_unit_interval(delta):
    with pytest.raises(pk.ValidationError, match=r"delta: expected a probability in \[0, 1\]"):
        ChanceConstraint(disk([0.0, 0.0], 0.3), delta=delta)


def test_delta_zero_is_rejected_for_the_smoothed_constraint():
    """The smoothed indicator is positive everywhere: E[s] <= 0 can never hold in the NLP."""
    with pytest.raises(pk.ValidationError, match=r"delta: .*got 0; .*can never be met"):
        ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.0)


@pytest.mark.parametrize("eps", [0.0, 1.0, -0.1, "x"])
def test_eps_outside_open_unit_interval(eps):
    with pytest.raises(pk.ValidationError, match=r"eps: expected a number in \(0, 1\)"):
        ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1, eps=eps)


def test_other_arguments(model):
    with pytest.raises(TypeError, match=r"MPCProblem\(\) got unexpected keyword argument\(s\): horizn"):
        MPCProblem(model, horizon=3, stage_cost=stage, n_reference=2, horizn=4)
    with pytest.raises(TypeError, match=r"model: expected a fitted KernelEmbedding or a DiscreteModel, got str"):
        MPCProblem("car", horizon=3, stage_cost=stage, n_reference=2)
    with pytest.raises(TypeError, match=r"stage_cost: expected a callable l\(x, u, r\)"):
        MPCProblem(model, horizon=3, stage_cost=1.0, n_reference=2)
    with pytest.raises(pk.ShapeError, match=r"stage_cost: expected a scalar CasADi expression, got shape \(2, 1\)"):
        MPCProblem(model, horizon=3, stage_cost=lambda x, u, r: x[:2] - r, n_reference=2)
    with pytest.raises(pk.ShapeError, match=r"n_reference: expected 2 \(the TrackingCost's\), got 3"):
        MPCProblem(model, horizon=3, stage_cost=TrackingCost([0, 1]), n_reference=3)
    with pytest.raises(pk.ValidationError, match=r"sharpness"):
        ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1, sharpness=0.0)
    with pytest.raises(pk.ValidationError, match=r"steps: expected one of"):
        ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1, steps="last")
    with pytest.raises(pk.ValidationError, match=r"penalty: expected a positive"):
        StateConstraint(lambda x: x[0], soft=True, penalty=-1.0)
    with pytest.raises(pk.ValidationError, match=r"solver: expected one of \['auto', 'ipopt', 'sqpmethod', 'fatrop', 'rti'\], got 'snopt'"):
        MPCController(MPCProblem(model, horizon=2, stage_cost=stage, n_reference=2), solver="snopt")
    with pytest.raises(pk.ValidationError, match=r"u_init: expected an input inside"):
        MPCController(MPCProblem(model, horizon=2, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX), u_init=[5.0, 0.0])


def test_non_separable_cost_with_an_embedding():
    data = uc.sample_data(30, rng=0)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75)).fit(data.X, data.U, data.Y)
    with pytest.raises(pk.ValidationError, match=r"additively separable"):
        MPCProblem(emb, horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x[:2] * u[0] - r), n_reference=2)
    unfitted = pk.KernelEmbedding(prior=uc.prior_model())
    with pytest.raises(pk.NotFittedError):
        MPCProblem(unfitted, horizon=3, stage_cost=stage, n_reference=2)
