"""A solver failure is reported and the previous plan's shifted input is applied."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.mpc import MPCController, MPCProblem, StateConstraint


def stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def problem():
    return MPCProblem(uc.true_model(), horizon=5, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, reference=uc.target(30))


class _FailingSolver:
    """Stands in for the nlpsol: raises as a crashing solver plugin would."""

    def __call__(self, **kwargs):
        raise RuntimeError("forced failure")


def _force_failure(ctrl):
    """Replace both nlpsol instances (cold and warm) by the failing stand-in."""
    ctrl.transcription.solver = _FailingSolver()
    ctrl.transcription.warm_solver = _FailingSolver()
    ctrl.transcription.warm_solver = _FailingSolver()


def test_failure_uses_the_shifted_previous_plan():
    ctrl = MPCController(problem(), solver="ipopt")
    model = uc.true_model()
    x = uc.X0.copy()
    first = ctrl.step(x, 0)
    assert first.info.status == "optimal" and not first.info.fallback
    plan_inputs = first.info.predicted_inputs
    x = model(x, first.u)[0]
    _force_failure(ctrl)
    second = ctrl.step(x, 1)
    assert second.info.status == "solver_failed" and second.info.fallback
    assert "forced failure" in second.info.solver_status
    np.testing.assert_array_equal(second.u, plan_inputs[1])
    assert np.isfinite(second.info.cost)
    # a second failure walks further along the same plan
    third = ctrl.step(model(x, second.u)[0], 2)
    np.testing.assert_array_equal(third.u, plan_inputs[2])
    np.testing.assert_array_equal(third.info.predicted_inputs[-1], plan_inputs[-1])


def test_real_ipopt_failure_on_the_first_step_falls_back_to_u_init():
    ctrl = MPCController(problem(), solver="ipopt", solver_options={"ipopt.max_iter": 1}, u_init=[0.5, 1.0])
    step = ctrl.step(uc.X0, 0)
    assert step.info.status == "solver_failed" and step.info.fallback
    assert step.info.solver_status == "Maximum_Iterations_Exceeded"
    np.testing.assert_array_equal(step.u, [0.5, 1.0])
    assert step.info.iterations == 1


def test_fallback_plan_is_predicted_from_the_measured_state():
    ctrl = MPCController(problem(), solver="ipopt")
    model = uc.true_model()
    first = ctrl.step(uc.X0, 0)
    x = model(uc.X0, first.u)[0] + np.array([0.05, -0.05, 0.1])  # a disturbed measurement
    _force_failure(ctrl)
    second = ctrl.step(x, 1)
    np.testing.assert_array_equal(second.info.predicted_states[0], x)
    np.testing.assert_allclose(second.info.predicted_states, model.rollout(x, inputs=second.info.predicted_inputs)[0], atol=1e-12)


def test_fallback_recomputes_the_slacks_of_the_plan_it_uses():
    """Soft x2 <= 0.2 with a small penalty: the fallback plan from a disturbed state violates it more
    than the solver's plan; max_slack and the cost are those of the fallback plan."""
    penalty = 1e-2
    soft = StateConstraint(lambda x: x[1] - 0.2, penalty=penalty)
    pb = MPCProblem(
        uc.true_model(), horizon=5, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, reference=uc.target(30), state_constraints=[soft]
    )
    ctrl = MPCController(pb, solver="ipopt")
    model = uc.true_model()
    first = ctrl.step(uc.X0, 0)
    assert first.info.status == "optimal" and first.info.max_slack > 0.02
    x = model(uc.X0, first.u)[0] + np.array([0.0, 0.3, 0.0])  # pushed further over the bound
    _force_failure(ctrl)
    second = ctrl.step(x, 1)
    assert second.info.fallback
    X, U, R = second.info.predicted_states, second.info.predicted_inputs, pb.reference_window(1)
    s = np.maximum(X[1:, 1] - 0.2, 0.0)
    assert second.info.max_slack == pytest.approx(np.max(s), rel=1e-12)
    assert second.info.max_slack > first.info.max_slack + 0.1
    expected = sum(float(np.sum((X[k + 1, :2] - R[k]) ** 2) + 1e-3 * np.sum((U[k] / [1.0, 10.0]) ** 2)) for k in range(5))
    expected += penalty * float(np.sum(s + s**2))
    assert second.info.cost == pytest.approx(expected, rel=1e-10)


def test_non_finite_first_step_weights_are_a_reported_failure():
    """The stage cost is infinite on the samples for r[2] = 0: the step falls back instead of raising."""
    data = uc.sample_data(60, rng=1)
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.75)).fit(data.X, data.U, data.Y)  # data-driven: c(Y) only
    pb = MPCProblem(
        emb, horizon=3, stage_cost=lambda x, u, r: ca.sumsqr(x[:2] - r[:2]) / r[2] + 1e-3 * ca.sumsqr(u), n_reference=3, input_box=uc.INPUT_BOX
    )
    ctrl = MPCController(pb, solver="ipopt")
    first = ctrl.step(uc.X0, 0, np.tile([1.0, 0.5, 1.0], (3, 1)))
    assert first.info.status == "optimal"
    second = ctrl.step(uc.X0, 1, np.tile([1.0, 0.5, 0.0], (3, 1)))
    assert second.info.status == "solver_failed" and second.info.fallback
    assert second.info.solver_status.startswith("weights:") and "non-finite" in second.info.solver_status
    np.testing.assert_array_equal(second.u, first.info.predicted_inputs[1])
    assert second.info.cost == np.inf
