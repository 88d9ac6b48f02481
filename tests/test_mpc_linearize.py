"""python-control integration (issue 12, item 4): linearize against finite differences, the LQR
terminal cost against control.dlqr on a linear plant, the input-change penalty, and clear errors."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.mpc import MPCController, MPCProblem

A = np.array([[1.0, 0.1], [0.0, 1.0]])
B = np.array([[0.005], [0.1]])


def linear_plant(offset=0.0):
    return pk.DiscreteModel.from_function(lambda x, u, p: ca.DM(A) @ x + ca.DM(B) @ u + offset, states=2, inputs=1, dt=0.1)


def _finite_differences(f, x, u, h=1e-6):
    fx = np.column_stack([(f(x + h * e, u) - f(x - h * e, u)) / (2 * h) for e in np.eye(x.size)])
    fu = np.column_stack([(f(x, u + h * e) - f(x, u - h * e)) / (2 * h) for e in np.eye(u.size)])
    return fx, fu


@pytest.fixture(scope="module")
def embedding():
    data = uc.sample_data(150, rng=1)
    return pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)


def test_linearize_model_and_embedding_match_finite_differences(embedding):
    x, u = np.array([0.2, -0.1, 0.7]), np.array([0.6, 1.5])
    for source in (uc.true_model(), embedding):
        pred = pk.mpc.PredictionModel(source)
        A_, B_, system = pk.linearize(source, x, u)
        fx, fu = _finite_differences(pred.next_state, x, u)
        np.testing.assert_allclose(A_, fx, atol=1e-7)
        np.testing.assert_allclose(B_, fu, atol=1e-7)
        assert isinstance(system, control.StateSpace) and system.isdtime()
        np.testing.assert_array_equal(system.A, A_)
    assert pk.linearize(uc.true_model(), x, u).system.dt == uc.true_model().dt


def test_linearize_bad_input():
    with pytest.raises(pk.ShapeError, match=r"^x: "):
        pk.linearize(linear_plant(), [1.0, 2.0, 3.0], [0.0])
    with pytest.raises(TypeError, match=r"model: expected a fitted KernelEmbedding or a DiscreteModel, got str"):
        pk.linearize("plant", [0.0, 0.0], [0.0])


def test_lqr_terminal_cost_equals_dlqr_on_a_linear_plant():
    Q, R = np.diag([2.0, 0.5]), np.array([[0.3]])
    target = (np.array([0.4, 0.0]), np.array([0.0]))
    problem = MPCProblem(linear_plant(), horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x) + ca.sumsqr(u),
                         terminal_cost="lqr", lqr_target=target, lqr_weights=(Q, R))
    _, P, _ = control.dlqr(A, B, Q, R)
    np.testing.assert_allclose(problem.lqr_P, P, rtol=1e-12)
    x = np.array([1.0, -2.0])
    d = x - target[0]
    np.testing.assert_allclose(float(problem.terminal(x, ca.DM(0, 1))), d @ P @ d, rtol=1e-12)
    # default weights: the stage cost's Hessians (2 I and 2 I here)
    default = MPCProblem(linear_plant(), horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x) + ca.sumsqr(u),
                         terminal_cost="lqr", lqr_target=target)
    np.testing.assert_allclose(default.lqr_P, control.dlqr(A, B, 2 * np.eye(2), 2 * np.eye(1))[1], rtol=1e-12)


def test_lqr_terminal_cost_clear_errors():
    kw = dict(horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x) + ca.sumsqr(u), terminal_cost="lqr")
    with pytest.raises(pk.ValidationError, match=r"the plant has no equilibrium at the target: \|f\(x\*, u\*\) - x\*\| = 0.1 > 1e-06"):
        MPCProblem(linear_plant(offset=0.1), lqr_target=([0.0, 0.0], [0.0]), **kw)
    with pytest.raises(pk.ValidationError, match=r"lqr_target: terminal_cost='lqr' needs the equilibrium"):
        MPCProblem(linear_plant(), **kw)
    with pytest.raises(pk.ValidationError, match=r"terminal_cost: expected a callable V\(x, r\) or 'lqr', got 'lq'"):
        MPCProblem(linear_plant(), **{**kw, "terminal_cost": "lq"})
    with pytest.raises(pk.ShapeError, match=r"lqr_weights Q: expected a \(2, 2\) matrix"):
        MPCProblem(linear_plant(), lqr_target=([0.0, 0.0], [0.0]), lqr_weights=(np.eye(3), [1.0]), **kw)
    with pytest.raises(pk.ValidationError, match=r"only with terminal_cost='lqr'"):
        MPCProblem(linear_plant(), horizon=3, stage_cost=kw["stage_cost"], lqr_target=([0.0, 0.0], [0.0]))


def test_input_change_penalty_adds_the_squared_differences():
    w = np.array([3.0])
    problem = MPCProblem(linear_plant(), horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x), input_change_penalty=w, input_rate=[5.0])
    tr = MPCController(problem, solver="ipopt").transcription
    U = np.array([[1.0], [0.5], [-1.0]])
    X = problem.prediction.rollout(np.zeros(2), U)[1:]
    base = sum(float(np.sum(x**2)) for x in X)
    first = tr.cost(tr.pack(U, X), tr.parameters(np.zeros(2), np.zeros((3, 0)), None))
    np.testing.assert_allclose(first, base + 3.0 * (0.5**2 + 1.5**2))
    later = tr.cost(tr.pack(U, X), tr.parameters(np.zeros(2), np.zeros((3, 0)), None, np.array([2.0])))
    np.testing.assert_allclose(later, base + 3.0 * (1.0 + 0.5**2 + 1.5**2))
    with pytest.raises(pk.ValidationError, match=r"input_change_penalty: expected finite weights >= 0"):
        MPCProblem(linear_plant(), horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x), input_change_penalty=[-1.0])
