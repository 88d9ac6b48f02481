"""Constraints that stay feasible (issue 12, item 3): state constraints are exact-penalty slacks by
default, ``hard=True`` keeps them strict and reports infeasibility; the penalty is exact above the
hard constraint's multiplier (a scalar problem with a known answer)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.mpc import MPCController, MPCProblem, StateConstraint, state_box

RHO, BOUND, REF = 0.1, 0.5, 1.0
#: min (u - 1)^2 + rho u^2 s.t. x_1 = u <= 0.5 from x_0 = 0: u* = 0.5, multiplier 2 (1 - u*) - 2 rho u* = 0.9
MULTIPLIER = 2 * (REF - BOUND) - 2 * RHO * BOUND
SOLVERS = ["ipopt", "sqpmethod", "fatrop", "rti"]


def plant():
    return pk.DiscreteModel.from_function(lambda x, u, p: x + u, states=1, inputs=1, dt=1.0)


def problem(constraint, box=(-5.0, 5.0)):
    return MPCProblem(
        plant(), horizon=1, stage_cost=lambda x, u, r: ca.sumsqr(x - r) + RHO * ca.sumsqr(u), n_reference=1,
        input_box=([box[0]], [box[1]]), state_constraints=[constraint],
    )


def upper(**kw):
    return StateConstraint(lambda x: x[0] - BOUND, **kw)


def steps(controller, x0, n):
    """``n`` steps at the same state (the real-time iteration's QPs converge there)."""
    return [controller.step(np.array([x0]), 0, [[REF]]) for _ in range(n)][-1]


@pytest.mark.parametrize("solver", SOLVERS)
def test_penalty_above_the_multiplier_is_exact(solver):
    hard = steps(MPCController(problem(upper(hard=True)), solver=solver), 0.0, 3)
    exact = steps(MPCController(problem(upper(penalty=1.5 * MULTIPLIER)), solver=solver), 0.0, 3)
    assert hard.info.status == exact.info.status == "optimal"
    # to the interior-point solvers' tolerance (the barrier keeps the slack just off 0)
    assert hard.u[0] == pytest.approx(BOUND, abs=1e-6) and exact.u[0] == pytest.approx(BOUND, abs=1e-6)
    assert exact.info.details["state_violation"] < 1e-6 and exact.info.max_slack < 1e-6


@pytest.mark.parametrize("solver", SOLVERS)
def test_penalty_below_the_multiplier_trades_violation_for_cost(solver):
    """Penalty P < 0.9: the optimum of (u - 1)^2 + rho u^2 + P (s + s^2), s = u - 0.5, is u = 2 / (2.2 + 2 P)."""
    P = 0.5
    out = steps(MPCController(problem(upper(penalty=P)), solver=solver), 0.0, 3)
    u = 2.0 / (2.0 + 2 * RHO + 2 * P)
    assert out.info.status == "optimal" and out.u[0] == pytest.approx(u, abs=1e-6)
    assert out.info.details["state_violation"] == pytest.approx(u - BOUND, abs=1e-6)
    assert out.info.max_slack == pytest.approx(u - BOUND, abs=1e-6)


def test_the_hard_multiplier_is_the_exactness_threshold():
    ctrl = MPCController(problem(upper(hard=True)), solver="ipopt", solver_options={"ipopt.tol": 1e-12})
    tr = ctrl.transcription
    out = ctrl._engine.solve(x0=np.zeros(tr.n_w), lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg, p=tr.parameters(np.zeros(1), np.array([[REF]]), None))
    assert out.lam_g[-1] == pytest.approx(MULTIPLIER, rel=1e-6)


@pytest.mark.parametrize("solver", SOLVERS)
def test_soft_never_fails_where_the_hard_one_is_infeasible(solver):
    """From x_0 = 1 with |u| <= 0.1 no plan reaches x_1 <= 0.5: the hard constraint fails (reported,
    with the fallback), the default one returns the least violation (u = -0.1) and reports it."""
    hard = MPCController(problem(upper(hard=True), box=(-0.1, 0.1)), solver=solver).step(np.array([1.0]), 0, [[REF]])
    soft = steps(MPCController(problem(upper(), box=(-0.1, 0.1)), solver=solver), 1.0, 3)
    assert hard.info.fallback and hard.info.status in ("infeasible", "solver_failed")
    assert soft.info.status == "optimal" and not soft.info.fallback
    assert soft.u[0] == pytest.approx(-0.1, abs=1e-6)
    assert soft.info.details["state_violation"] == pytest.approx(0.4, abs=1e-6)


def test_ipopt_reports_infeasibility_honestly():
    out = MPCController(problem(upper(hard=True), box=(-0.1, 0.1)), solver="ipopt").step(np.array([1.0]), 0, [[REF]])
    assert out.info.status == "infeasible" and out.info.fallback
    assert "Infeasible_Problem_Detected" in out.info.solver_status
    assert out.info.details["state_violation"] == pytest.approx(0.5, abs=1e-9)  # the fallback plan u_init = 0: x_1 = 1


def test_violation_over_a_run_and_summary():
    res = pk.simulate(plant(), MPCController(problem(upper(penalty=0.5)), solver="ipopt"), [0.0], 3, reference=np.ones((3, 1)))
    assert res.state_violation.shape == (3,) and np.all(res.state_violation > 0)
    assert res.infos[0].summary()["state_violation"] == pytest.approx(res.state_violation[0])


def test_hard_and_the_former_soft_spelling():
    assert not upper().hard and upper().soft and upper().penalty == pk.mpc.DEFAULT_STATE_PENALTY
    assert (upper(soft=True).hard, upper(soft=False).hard) == (False, True)
    assert upper(hard=True).soft is False
    assert state_box([-1.0], [1.0], hard=True).hard and not state_box([-1.0], [1.0]).hard
    with pytest.raises(pk.ValidationError, match=r"hard, soft: contradictory"):
        upper(hard=True, soft=True)
    with pytest.raises(TypeError, match=r"hard: expected True or False, got 'yes'"):
        upper(hard="yes")
    with pytest.raises(TypeError, match=r"positional"):
        state_box([-1.0], [1.0], True)


def test_hpipm_rejects_the_slacks_of_the_last_stage_clearly():
    with pytest.raises(pk.ValidationError, match=r"'hpipm' takes no controls on the last stage.*exact-penalty.*or hard=True"):
        MPCController(problem(upper()), solver="rti", solver_options={"qpsol": "hpipm"})
    assert MPCController(problem(upper(hard=True)), solver="rti", solver_options={"qpsol": "hpipm"}).solver == "rti"


def test_cartpole_with_the_prior_stabilises_under_the_exact_penalty_where_the_hard_limit_fails():
    """Issue 12's case: the cart-pole with |p| <= 0.5 and a wrong model (here the prior alone, cheap);
    seed 2 of examples/cartpole_mpc.py, where the hard limit becomes infeasible and the pole falls."""
    from pikempc.models import cartpole as cp

    Q = ca.DM(np.diag([10.0, 0.1, 10.0, 0.1]))
    terminal, _ = pk.mpc.lqr_terminal_cost(cp.prior_model(), np.zeros(4), np.zeros(1), np.diag(Q.full()), [0.01])
    inf = np.inf
    runs = {}
    for hard in (False, True):
        limit = state_box([-0.5, -inf, -inf, -inf], [0.5, inf, inf, inf], hard=hard)
        pb = MPCProblem(cp.prior_model(), horizon=10, stage_cost=lambda x, u, r: ca.bilin(Q, x, x) + 0.01 * u[0] ** 2,
                        terminal_cost=terminal, input_box=cp.INPUT_BOX, state_constraints=[limit])
        runs[hard] = pk.simulate(cp.true_model(), MPCController(pb), cp.initial_state(2), 60, disturbance=cp.disturbance, rng=1002)
    soft, hard = runs[False], runs[True]
    assert not np.any(soft.fallback) and set(soft.status) == {"optimal"}
    assert np.max(np.abs(soft.states[:, 2])) < 0.5 and np.all(np.abs(soft.states[-10:, [0, 2]]) < 0.1)
    assert 0 < np.max(np.abs(soft.states[:, 0])) - 0.5 < 0.05  # a small violation, reported in the plan
    assert np.max(soft.state_violation) > 0
    assert "infeasible" in hard.status and np.max(np.abs(hard.states[:, 2])) > np.pi / 2  # the pole fell
