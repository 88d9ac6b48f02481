"""The MPC solvers (issue 12, item 1): every solver reaches the known optimum of a linear-quadratic
problem, the real-time iteration converges to IPOPT's solution at a fixed state, fatrop's stage
order, and clear errors for unknown solvers and options."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.control.solvers import MPC_SOLVERS, mpc_backend
from pikempc.models import unicycle as uc
from pikempc.mpc import MPCController, MPCProblem, state_box
from pikempc.mpc.stages import StageOrder

A = np.array([[1.0, 0.1], [0.0, 1.0]])
B = np.array([[0.005], [0.1]])
H, RHO = 4, 0.1
X0 = np.array([1.0, -0.5])


def linear_plant():
    return pk.DiscreteModel.from_function(lambda x, u, p: ca.DM(A) @ x + ca.DM(B) @ u, states=2, inputs=1, dt=0.1)


def lq_problem(**kw):
    return MPCProblem(linear_plant(), horizon=H, stage_cost=lambda x, u, r: ca.sumsqr(x) + RHO * ca.sumsqr(u),
                      input_box=([-50.0], [50.0]), **kw)


def lq_optimum():
    """min sum_k |x_{k+1}|^2 + rho u_k^2 with x = S x0 + T u: (T'T + rho I) u = -T'S x0."""
    S = np.vstack([np.linalg.matrix_power(A, k + 1) for k in range(H)])
    T = np.zeros((2 * H, H))
    for k in range(H):
        for j in range(k + 1):
            T[2 * k : 2 * k + 2, j] = (np.linalg.matrix_power(A, k - j) @ B).ravel()
    return np.linalg.solve(T.T @ T + RHO * np.eye(H), -T.T @ S @ X0)


@pytest.mark.parametrize("solver", MPC_SOLVERS)
def test_every_solver_reaches_the_known_optimum(solver):
    step = MPCController(lq_problem(), solver=solver).step(X0, 0)
    assert step.info.status == "optimal", step.info.solver_status
    np.testing.assert_allclose(step.info.predicted_inputs.ravel(), lq_optimum(), atol=1e-5)


def test_one_rti_step_solves_the_linear_quadratic_problem_from_any_point():
    ctrl = MPCController(lq_problem(), solver="rti")
    tr, rti = ctrl.transcription, ctrl._engine.iteration
    p = tr.parameters(X0, np.zeros((H, 0)), None)
    out = rti.step(np.zeros(tr.n_w), np.zeros(tr.n_g), p, tr.lbw, tr.ubw, tr.lbg, tr.ubg)
    assert out.success and out.iterations == 1
    np.testing.assert_allclose(tr.unpack(out.x)[0].ravel(), lq_optimum(), atol=1e-8)


def _stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-2 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


@pytest.mark.parametrize("reuse", [False, True])
def test_rti_converges_to_ipopt_at_a_fixed_state(reuse):
    """The nonlinear unicycle: repeated real-time iterations from a perturbed start at one state and
    reference converge to IPOPT's solution (``reuse``: each Hessian kept for three QPs, as ``reuse_hessian``)."""
    problem = MPCProblem(uc.true_model(), horizon=4, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX)
    ref = np.tile([0.3, 0.4], (4, 1))
    ipopt = MPCController(problem, solver="ipopt", solver_options={"ipopt.tol": 1e-12}).step(uc.X0, 0, ref)
    ctrl = MPCController(problem, solver="rti", solver_options={"iterations": 1})
    tr, rti = ctrl.transcription, ctrl._engine.iteration
    p = tr.parameters(uc.X0, ref, None)
    U = ipopt.info.predicted_inputs + np.array([0.1, -0.3])
    w, lam = tr.pack(U, problem.prediction.rollout(uc.X0, U)[1:]), np.zeros(tr.n_g)
    steps = []
    for i in range(30 if reuse else 15):
        out = rti.step(w, lam, p, tr.lbw, tr.ubw, tr.lbg, tr.ubg, hessian=rti.last_hessian if reuse and i % 3 else None)
        assert out.success, out.status
        steps.append(np.max(np.abs(out.x - w)))
        w, lam = out.x, out.lam_g
    np.testing.assert_allclose(tr.unpack(w)[0], ipopt.info.predicted_inputs, atol=1e-6)
    assert steps[-1] < 1e-8 < steps[0]


def test_rti_fallback_and_cold_start_are_reported(monkeypatch):
    first = MPCController(lq_problem(), solver="rti", solver_options={"cold_iterations": 0}).step(X0, 0)
    assert first.info.solver_status.startswith("cold start, ipopt:") and not first.info.details["solver_fallback"]
    ctrl = MPCController(lq_problem(), solver="rti")
    cold = ctrl.step(X0, 0)  # the default cold start: QPs from zero multipliers
    assert cold.info.solver_status.startswith("cold start, 6 QPs: daqp:") and cold.info.iterations == 6
    np.testing.assert_allclose(cold.u, first.u, atol=1e-8)  # a convex problem: the same optimum
    x = linear_plant()(X0, first.u)[0]
    assert ctrl.step(x, 1).info.solver_status.startswith("daqp:")
    rti = ctrl._engine.iteration
    monkeypatch.setattr(rti, "solver", lambda **kw: (_ for _ in ()).throw(RuntimeError("qp crashed")))
    step = ctrl.step(x, 2)
    assert step.info.status == "optimal" and step.info.details["solver_fallback"] is True
    assert "qp crashed" in step.info.solver_status and "; ipopt: Solve_Succeeded" in step.info.solver_status


@pytest.mark.parametrize("options", [{"qpsol": "daqp"}, {"hessian": "gauss-newton"}, {"qpsol": "daqp", "hessian": "gauss-newton"}])
def test_rti_options_reach_the_lq_optimum(options):
    """Linear dynamics and a quadratic cost: the Gauss-Newton Hessian is the exact one, and every QP solver gives the optimum."""
    problem = lq_problem()
    tr = MPCController(problem, solver="ipopt").transcription
    step = MPCController(problem, solver="rti", solver_options=options).step(X0, 0)
    np.testing.assert_allclose(step.info.predicted_inputs.ravel(), lq_optimum(), atol=1e-7)
    assert tr.n_w and step.info.status == "optimal" and not step.info.details["solver_fallback"]
    with pytest.raises(pk.ValidationError, match=r"hessian: expected one of \['exact', 'gauss-newton'\], got 'bfgs'"):
        MPCController(problem, solver="rti", solver_options={"hessian": "bfgs"})
    with pytest.raises(pk.ValidationError, match=r"cold_iterations'\]"):
        MPCController(problem, solver="rti", solver_options={"cold_iterations": -1})


def test_auto_is_rti_without_and_ipopt_with_state_constraints():
    assert MPCController(lq_problem()).solver == "rti"
    assert MPCController(lq_problem(input_rate=[0.5])).solver == "rti"  # rate limits keep it (measured, see MPCController)
    for hard in (False, True):  # exact-penalty (default) or strict: both keep IPOPT (measured on the cart-pole)
        constrained = lq_problem(state_constraints=[state_box([-5.0, -5.0], [5.0, 5.0], hard=hard)])
        assert MPCController(constrained).solver == "ipopt"


def test_stage_order_is_a_permutation_with_stage_sizes():
    problem = lq_problem(state_constraints=[state_box([-5.0, -np.inf], [5.0, np.inf])])
    tr = MPCController(problem, solver="ipopt").transcription
    order = StageOrder(tr)
    np.testing.assert_array_equal(np.sort(order.w_order), np.arange(tr.n_w))
    np.testing.assert_array_equal(np.sort(order.g_order), np.arange(tr.n_g))
    assert order.nx == [0] + [2] * H and order.nu == [1] + [1 + 2] * (H - 1) + [2] and order.ng == [0] + [2] * H
    v = np.arange(tr.n_w, dtype=float)
    np.testing.assert_array_equal(order.w_back(order.to_stage(x0=v)["x0"]), v)


def test_clear_errors():
    with pytest.raises(pk.ValidationError, match=r"^solver: expected one of \['auto', 'ipopt', 'sqpmethod', 'fatrop', 'rti'\], got 'acados'$"):
        MPCController(lq_problem(), solver="acados")
    with pytest.raises(pk.ValidationError, match=r"solver_options: with solver='rti' expected keys among .*got \['ipopt.tol'\]"):
        MPCController(lq_problem(), solver="rti", solver_options={"ipopt.tol": 1e-9})
    with pytest.raises(pk.ValidationError, match=r"^qpsol: expected one of \['qrqp', 'osqp', 'hpipm', 'daqp'\], got 'gurobi'$"):
        MPCController(lq_problem(), solver="rti", solver_options={"qpsol": "gurobi"})
    with pytest.raises(pk.ValidationError, match=r"'fallback' must name an NLP solver"):
        MPCController(lq_problem(), solver="rti", solver_options={"fallback": "rti"})
    with pytest.raises(pk.ValidationError, match=r"input-rate rows u_k - u_\{k-1\} couple stages"):
        MPCController(lq_problem(input_rate=[1.0]), solver="fatrop")
    assert mpc_backend("fatrop").stagewise
