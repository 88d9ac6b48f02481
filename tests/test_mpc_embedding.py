"""The MPC on an embedding: symbolic pieces agree with the core, H = 1 equals the continuous-u controller,
and the warm start saves IPOPT iterations."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control import ActionSetController, ContinuousController, Controller, TrackingCost
from pikempc.mpc import MPCController, MPCProblem, PredictionModel
from pikempc.simulate import simulate


@pytest.fixture(scope="module")
def embedding():
    data = uc.sample_data(200, rng=3)
    return pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)


@pytest.mark.parametrize("standardize", [False, True])
def test_prediction_features_and_mean_match_core(standardize):
    data = uc.sample_data(60, rng=1)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.6), standardize=standardize).fit(data.X, data.U, data.Y)
    pred = PredictionModel(emb)
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    mine, core = pred.terms(x, u)[0], pk.symbolic_features(emb, x, u)
    z = ca.vertcat(x, u)
    f = ca.Function("f", [x, u], [mine, core, ca.jacobian(mine, z), ca.jacobian(core, z)])
    rng = np.random.default_rng(0)
    for _ in range(5):
        xv, uv = rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 2)
        a, b, ja, jb = (np.asarray(v) for v in f(xv, uv))
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(ja, jb, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(np.asarray(pred.mean(xv, uv)).ravel(), emb.predict(xv, uv)[0], rtol=1e-10, atol=1e-12)


def test_first_step_cost_is_the_embedded_cost(embedding):
    """The NLP's first-step cost equals the core EmbeddedCost (plus the input part) at any plan."""
    stage = lambda x, u, r: ca.sumsqr(x[:2] - r) + 0.01 * ca.sumsqr(u)  # noqa: E731
    ctrl = MPCController(MPCProblem(embedding, horizon=3, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX))
    tr = ctrl.transcription
    ec = embedding.embedded_cost(lambda y, r: ca.sumsqr(y[:2] - r), n_params=2)
    rng = np.random.default_rng(1)
    for _ in range(4):
        x, ref = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, (3, 2))
        U, X = uc.INPUT_BOX.sample(3, rng), rng.uniform(-1, 1, (3, 3))
        p = tr.parameters(x, ref, ctrl.embedded_cost.weights(ref[0]))
        expected = ec(x, U[0], ref[0])[0] + 0.01 * float(U[0] @ U[0])
        assert float(tr.first_cost(tr.pack(U, X), p)) == pytest.approx(expected, rel=1e-10, abs=1e-12)


@pytest.fixture(scope="module")
def paper_embedding():
    data = uc.sample_data(200, rng=3)
    return pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3, form="paper").fit(data.X, data.U, data.Y)


def test_horizon_one_matches_continuous_controller(paper_embedding):
    """The same one-step problem through two transcriptions. (In the residual form the two can settle in
    different near-tied local minima of the turn rate after a few steps, so the closed loops are compared
    in the paper form; the first-step costs of both forms are compared in test_first_step_cost_is_the_embedded_cost.)"""
    embedding = paper_embedding
    cost = TrackingCost([0, 1])
    continuous = ContinuousController(ActionSetController(embedding, actions=uc.action_set(), cost=cost), box=uc.INPUT_BOX)
    mpc = MPCController(
        MPCProblem(embedding, horizon=1, stage_cost=cost, input_box=uc.INPUT_BOX),
        solver="ipopt",
        warm_start=False,
        actions=uc.action_set(),
        solver_options={"ipopt.tol": 1e-8},
    )
    kw = dict(x0=uc.X0, n_steps=15, reference=uc.target(15), disturbance=uc.disturbance)
    a = simulate(uc.true_model(), continuous, rng=5, **kw)
    b = simulate(uc.true_model(), mpc, rng=5, **kw)
    assert all(s == "optimal" for s in b.status)
    np.testing.assert_allclose(b.inputs, a.inputs, atol=1e-4)
    np.testing.assert_allclose(b.costs, a.costs, rtol=1e-6, atol=1e-8)


def test_warm_start_reduces_iterations(embedding):
    """The shifted primal start alone (warm and cold controllers with the same IPOPT options):
    measured 359 against 412 iterations over the 20 steps (-13 %); asserted loosely."""
    stage = lambda x, u, r: ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))  # noqa: E731
    problem = MPCProblem(embedding, horizon=5, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX)
    kw = dict(x0=uc.X0, n_steps=20, reference=uc.target(20), disturbance=uc.disturbance, rng=2)
    warm = simulate(uc.true_model(), MPCController(problem, solver="ipopt", warm_start=True, warm_solver_options={}), **kw)
    cold = simulate(uc.true_model(), MPCController(problem, solver="ipopt", warm_start=False), **kw)
    its_warm = sum(i.iterations for i in warm.infos)
    its_cold = sum(i.iterations for i in cold.infos)
    assert its_warm < 0.9 * its_cold, (its_warm, its_cold)


class _Spy:
    """Records which nlpsol instance a step calls (or fails like a crashing plugin)."""

    def __init__(self, solver, name, log):
        self.solver, self.name, self.log, self.fail = solver, name, log, False

    def __call__(self, **kwargs):
        self.log.append((self.name, "lam_x0" in kwargs))
        if self.fail:
            raise RuntimeError("forced failure")
        return self.solver(**kwargs)

    def stats(self):
        return self.solver.stats()


def test_warm_start_options_apply_only_to_warm_solves(embedding):
    """WARM_START_IPOPT (mu_init = 1e-6, warm_start_init_point) only where previous duals exist."""
    stage = lambda x, u, r: ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))  # noqa: E731
    problem = MPCProblem(embedding, horizon=5, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, reference=uc.target(20))
    warm, cold = MPCController(problem, solver="ipopt"), MPCController(problem, solver="ipopt", warm_start=False)
    # the first step of a run is a cold solve: the same options, so the same iterations and input
    a, b = warm.step(uc.X0, 0), cold.step(uc.X0, 0)
    assert a.info.iterations == b.info.iterations
    np.testing.assert_array_equal(a.u, b.u)
    tr, log = warm.transcription, []
    assert tr.warm_solver is not None and tr.warm_solver is not tr.solver
    tr.solver, tr.warm_solver = _Spy(tr.solver, "cold", log), _Spy(tr.warm_solver, "warm", log)
    x = uc.true_model()(uc.X0, a.u)[0]
    assert warm.step(x, 1).info.status == "optimal"
    tr.solver.fail = tr.warm_solver.fail = True
    warm.step(x, 2)  # fails: the fallback forgets the duals
    tr.solver.fail = tr.warm_solver.fail = False
    assert warm.step(x, 3).info.status == "optimal"
    assert warm.step(x, 4).info.status == "optimal"
    assert log == [("warm", True), ("warm", True), ("cold", False), ("warm", True)]
    # without warm-start options there is one instance
    assert MPCController(problem, solver="ipopt", warm_solver_options={}).transcription.warm_solver is None


def test_plan_is_consistent_with_the_mean_prediction(embedding):
    # the cold start's QPs converge with enough of them (the default 6 stop before: RTI's plans are approximate)
    ctrl = MPCController(MPCProblem(embedding, horizon=4, stage_cost=TrackingCost([0, 1]), input_box=uc.INPUT_BOX, reference=uc.target(30)),
                         solver_options={"cold_iterations": 30})
    assert isinstance(ctrl, Controller) and ctrl.reference_horizon == 4
    step = ctrl.step(uc.X0, 0)
    roll = embedding.rollout(uc.X0, inputs=step.info.predicted_inputs)[0]
    np.testing.assert_allclose(step.info.predicted_states, roll, atol=1e-6)
    assert step.info.predicted_states.shape == (5, 3) and step.info.predicted_inputs.shape == (4, 2)
    # the stored reference shifts with t
    np.testing.assert_array_equal(ctrl.problem.reference_window(3), uc.target(30)[3:7])
    np.testing.assert_array_equal(ctrl.problem.reference_window(28), uc.target(30)[[28, 29, 29, 29]])


def test_the_first_step_prior_is_built_once(embedding, monkeypatch):
    """Cost, mean prediction and chance constraint share one symbolic f~(x0, u0)."""
    from pikempc.mpc import ChanceConstraint, Transcription, disk

    stage = lambda x, u, r: ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u)  # noqa: E731
    problem = MPCProblem(
        embedding, horizon=3, stage_cost=stage, n_reference=2, chance_constraints=[ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1)]
    )
    calls = []
    prior = embedding.prior_
    original = type(prior).symbolic
    monkeypatch.setattr(type(prior), "symbolic", lambda self, *a, **k: calls.append(str(a[0])) or original(self, *a, **k))
    Transcription(problem)
    assert sum(c.startswith("[x0") for c in calls) == 1  # (the later stages' mean step is one function of its own x)
