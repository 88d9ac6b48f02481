"""Constraints on the closed loop: input box and rate, hard and soft state constraints, chance constraints."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.mpc import ChanceConstraint, MPCController, MPCProblem, StateConstraint, disk, state_box
from pikempc.simulate import simulate

RATE = np.array([0.2, 3.0])


def stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


@pytest.mark.parametrize("hard", [True, False])
def test_hard_constraints_hold_on_the_closed_loop(hard):
    """True model, no noise: the x2 <= 0.2 bound (strict, or the default exact penalty), the input
    box and the rate limit hold exactly."""
    model = uc.true_model()
    problem = MPCProblem(
        model, horizon=5, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, input_rate=RATE,
        state_constraints=[state_box(None, [np.inf, 0.2, np.inf], hard=hard)],
    )
    res = simulate(model, MPCController(problem, solver="ipopt"), uc.X0, 25, reference=uc.target(25))
    assert all(s == "optimal" for s in res.status)
    assert np.max(res.states[:, 1]) <= 0.2 + 1e-6
    assert np.max(res.state_violation) <= 1e-6
    assert np.max(res.states[:, 1]) > 0.15  # the bound is active: the target asks for x2 = 0.5
    assert np.all(uc.INPUT_BOX.contains(res.inputs, tol=0.0))
    assert np.all(np.abs(np.diff(res.inputs, axis=0)) <= RATE + 1e-9)


def test_soft_state_constraint_trades_violation_for_penalty():
    model = uc.true_model()
    bound = lambda x: x[1] - 0.2  # noqa: E731
    kw = dict(n_reference=2, input_box=uc.INPUT_BOX)
    strict = MPCController(MPCProblem(model, horizon=5, stage_cost=stage, state_constraints=[StateConstraint(bound, penalty=1e4)], **kw))
    loose = MPCController(MPCProblem(model, horizon=5, stage_cost=stage, state_constraints=[StateConstraint(bound, penalty=1e-2)], **kw))
    ref = uc.target(5)
    a, b = strict.step(uc.X0, 0, ref), loose.step(uc.X0, 0, ref)
    assert np.max(a.info.predicted_states[:, 1]) <= 0.2 + 1e-3 and a.info.max_slack < 1e-3
    assert np.max(b.info.predicted_states[:, 1]) > 0.22 and b.info.max_slack > 0.02


@pytest.fixture(scope="module")
def obstacle_setup():
    data = uc.sample_data(300, rng=11)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)
    return emb, np.array([0.0, 0.0]), 0.3


def test_chance_constraint_holds_in_embedded_probability(obstacle_setup):
    emb, center, radius = obstacle_setup
    delta = 0.05
    goal = np.array([[0.8, 0.0]])
    chance = ChanceConstraint(disk(center, radius), delta=delta, sharpness=20.0)
    problem = MPCProblem(emb, horizon=6, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance], reference=goal)
    x0 = np.array([-0.8, 0.05, np.pi / 2])
    res = simulate(uc.true_model(), MPCController(problem), x0, 25, reference=np.repeat(goal, 25, axis=0), disturbance=uc.disturbance, rng=4)
    ok = [i for i in res.infos if i.status == "optimal"]
    assert len(ok) >= 20
    smoothed = np.array([i.smoothed_probability[0] for i in ok])
    assert np.all(smoothed <= delta + 1e-6)
    # the reported exact-indicator probability is the embedding's own expectation of the indicator
    inside = lambda Y: (np.linalg.norm(Y[:, :2] - center, axis=1) < radius).astype(float)  # noqa: E731
    for k in (0, 5, 10):
        expected = emb.expectation(inside, res.states[k], res.inputs[k])[0]
        assert res.infos[k].embedded_probability[0] == pytest.approx(expected, abs=1e-9)
    # and the vehicle does not drive through the obstacle
    assert np.min(np.linalg.norm(res.states[:, :2] - center, axis=1)) > radius - 0.05
    # the shifted smoothed indicator bounds (1 - eps) 1{A}: the exact embedded probability meets
    # delta / (1 - eps) at every step (an estimate for signed weights, checked on this scenario)
    exact = np.array([i.embedded_probability[0] for i in res.infos])
    assert np.all(exact <= delta / (1.0 - chance.eps) + 1e-6), exact.max()


def test_chance_constraint_on_a_model_is_deterministic():
    model = uc.true_model()
    chance = ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1, sharpness=30.0)
    problem = MPCProblem(model, horizon=6, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance])
    res = simulate(model, MPCController(problem), np.array([-0.8, 0.0, np.pi / 2]), 20, reference=np.tile([0.8, 0.0], (20, 1)))
    d = np.linalg.norm(res.states[:, :2], axis=1)
    # s(y) <= 0.1 means a margin of log(9)/30 = 0.073 outside the disk
    assert np.min(d) >= 0.3 + np.log(9.0) / 30.0 - 1e-4
    assert all(i.embedded_probability[0] == 0.0 for i in res.infos)


@pytest.mark.parametrize("delta", [0.6, 0.05])
def test_chance_constraint_on_the_true_model_never_enters_the_set(delta):
    """s >= 1 - eps inside A, so s(x_1) <= delta < 1 - eps keeps every predicted (= actual) state outside A.

    With the unshifted sigmoid (1/2 on the boundary) delta = 0.6 let the closed loop into the disk.
    """
    model = uc.true_model()
    chance = ChanceConstraint(disk([0.0, 0.0], 0.3), delta=delta, sharpness=20.0)
    problem = MPCProblem(model, horizon=6, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance])
    res = simulate(model, MPCController(problem), np.array([-0.8, 0.0, np.pi / 2]), 25, reference=np.tile([0.8, 0.0], (25, 1)))
    assert all(s == "optimal" for s in res.status)
    d = np.linalg.norm(res.states[:, :2], axis=1)
    assert np.min(d) > 0.3, np.min(d)
    assert all(i.embedded_probability[0] == 0.0 for i in res.infos)
    assert all(i.smoothed_probability[0] <= delta + 1e-6 for i in res.infos)


def test_soft_chance_constraint_stays_solvable_where_the_hard_one_is_infeasible():
    """Starting inside the obstacle no input meets delta: the hard constraint fails (reported), the soft one pays a slack."""
    model = uc.true_model()
    x0 = np.array([0.0, 0.0, np.pi / 2])
    kw = dict(n_reference=2, input_box=uc.INPUT_BOX)
    hard = ChanceConstraint(disk([0.0, 0.0], 0.5), delta=0.05, steps="first")
    soft = ChanceConstraint(disk([0.0, 0.0], 0.5), delta=0.05, steps="first", soft=True, penalty=10.0)
    a = MPCController(MPCProblem(model, horizon=3, stage_cost=stage, chance_constraints=[hard], **kw)).step(x0, 0, np.tile([1.0, 0.0], (3, 1)))
    b = MPCController(MPCProblem(model, horizon=3, stage_cost=stage, chance_constraints=[soft], **kw)).step(x0, 0, np.tile([1.0, 0.0], (3, 1)))
    assert a.info.status == "infeasible" and a.info.fallback and "Infeasible" in a.info.solver_status
    assert b.info.status == "optimal" and not b.info.fallback
    assert b.info.max_slack == pytest.approx(b.info.smoothed_probability[0] - 0.05, abs=1e-6)
    assert b.info.embedded_probability[0] == 1.0  # still inside after one step


def test_callable_reference_and_terminal_cost_with_an_embedding(obstacle_setup):
    emb = obstacle_setup[0]
    ref = lambda k: np.array([0.1 * k - 1.0, 0.0])  # noqa: E731
    problem = MPCProblem(
        emb, horizon=4, stage_cost=stage, terminal_cost=lambda x, r: 10 * ca.sumsqr(x[:2] - r), n_reference=2, input_box=uc.INPUT_BOX, reference=ref
    )
    np.testing.assert_allclose(problem.reference_window(2), [[-0.8, 0.0], [-0.7, 0.0], [-0.6, 0.0], [-0.5, 0.0]])
    ctrl = MPCController(problem)
    step = ctrl.step(uc.X0, 2)
    assert step.info.status == "optimal"
    # the objective reported is the NLP's: first-step embedded cost + mean-propagated stages + terminal
    tr = ctrl.transcription
    p = tr.parameters(uc.X0, problem.reference_window(2), ctrl.embedded_cost.weights(problem.reference_window(2)[0]))
    w = tr.pack(step.info.predicted_inputs, step.info.predicted_states[1:])
    assert step.info.cost == pytest.approx(float(tr.objective(w, p)), rel=1e-12)
    X = step.info.predicted_states
    R = problem.reference_window(2)
    U = step.info.predicted_inputs
    later = sum(float(np.sum((X[k + 1, :2] - R[k]) ** 2) + 1e-3 * np.sum((U[k] / [1.0, 10.0]) ** 2)) for k in range(1, 4))
    first = float(ctrl.embedded_cost(uc.X0, U[0], R[0])[0]) + 1e-3 * float(np.sum((U[0] / [1.0, 10.0]) ** 2))
    assert step.info.cost == pytest.approx(first + later + 10 * float(np.sum((X[4, :2] - R[3]) ** 2)), rel=1e-8)
