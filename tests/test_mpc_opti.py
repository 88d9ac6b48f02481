"""With the true model as prediction model (no noise) the MPC equals an independent Opti solution."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from pikempc.models import unicycle as uc
from pikempc.mpc import MPCController, MPCProblem, state_box

H = 6
RATE = np.array([0.3, 4.0])
X2_MAX = 0.25


def stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def terminal(x, r):
    return 5.0 * ca.sumsqr(x[:2] - r)


def opti_solution(model, x0, reference, u_prev):
    """The same H-step problem written directly with casadi.Opti (single + explicit states)."""
    opti = ca.Opti()
    X = opti.variable(3, H + 1)
    U = opti.variable(2, H)
    p = ca.DM(model.signature.parameter_vector())
    opti.subject_to(X[:, 0] == x0)
    J = 0
    for k in range(H):
        opti.subject_to(X[:, k + 1] == model.function(X[:, k], U[:, k], p))
        r = ca.DM(reference[k])
        J += ca.sumsqr(X[:2, k + 1] - r) + 1e-3 * ca.sumsqr(U[:, k] / ca.DM([1.0, 10.0]))
        opti.subject_to(opti.bounded(uc.INPUT_BOX.low, U[:, k], uc.INPUT_BOX.high))
        if k > 0 or u_prev is not None:
            prev = ca.DM(u_prev) if k == 0 else U[:, k - 1]
            opti.subject_to(opti.bounded(-RATE, U[:, k] - prev, RATE))
        opti.subject_to(X[1, k + 1] <= X2_MAX)
    J += 5.0 * ca.sumsqr(X[:2, H] - ca.DM(reference[H - 1]))
    opti.minimize(J)
    opti.set_initial(U, np.tile([0.85, 0.0], (H, 1)).T)
    opti.set_initial(X, np.tile(x0, (H + 1, 1)).T)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
    sol = opti.solve()
    return np.asarray(sol.value(U)).T, np.asarray(sol.value(X)).T


@pytest.fixture(scope="module")
def controller():
    model = uc.true_model()
    problem = MPCProblem(
        model,
        horizon=H,
        stage_cost=stage,
        terminal_cost=terminal,
        n_reference=2,
        input_box=uc.INPUT_BOX,
        input_rate=RATE,
        state_constraints=[state_box([-np.inf, -np.inf, -np.inf], [np.inf, X2_MAX, np.inf])],
    )
    return model, MPCController(problem, solver="ipopt", solver_options={"ipopt.tol": 1e-10})


def test_first_step_matches_opti(controller):
    model, ctrl = controller
    ctrl.reset()
    x0 = uc.X0
    ref = uc.target(H)
    step = ctrl.step(x0, 0, ref)
    U_ref, X_ref = opti_solution(model, x0, ref, None)
    assert step.info.status == "optimal"
    np.testing.assert_allclose(step.info.predicted_inputs, U_ref, atol=1e-5)
    np.testing.assert_allclose(step.info.predicted_states, X_ref, atol=1e-5)
    np.testing.assert_allclose(step.u, U_ref[0], atol=1e-5)


def test_receding_steps_match_opti_with_rate_limit(controller):
    """Three closed-loop steps on the noise-free true model: each plan equals Opti's (rate limit on u_0 active)."""
    model, ctrl = controller
    ctrl.reset()
    x = uc.X0.copy()
    target = uc.target(40)
    u_prev = None
    for t in range(3):
        ref = target[t : t + H]
        step = ctrl.step(x, t, ref)
        U_ref, X_ref = opti_solution(model, x, ref, u_prev)
        np.testing.assert_allclose(step.info.predicted_inputs, U_ref, atol=1e-5)
        np.testing.assert_allclose(step.info.predicted_states, X_ref, atol=1e-5)
        u_prev = step.u
        x = model(x, step.u)[0]


def test_sqpmethod_matches_ipopt():
    model = uc.true_model()
    problem = MPCProblem(model, horizon=3, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX)
    ref = uc.target(3) + 0.05
    a = MPCController(problem, solver="ipopt", solver_options={"ipopt.tol": 1e-10}).step(uc.X0, 0, ref)
    b = MPCController(problem, solver="sqpmethod", solver_options={"tol_du": 1e-10, "tol_pr": 1e-10}).step(uc.X0, 0, ref)
    assert a.info.status == "optimal" and b.info.status == "optimal", (a.info.solver_status, b.info.solver_status)
    np.testing.assert_allclose(b.info.predicted_inputs, a.info.predicted_inputs, atol=1e-5)
