"""A solver failure is reported and the previous plan's shifted input is applied."""

from __future__ import annotations

import casadi as ca
import numpy as np

from models import unicycle as uc
from pikempc.mpc import MPCController, MPCProblem


def stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def problem():
    return MPCProblem(uc.true_model(), 5, stage, n_reference=2, input_box=uc.INPUT_BOX, reference=uc.target(30))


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
    ctrl = MPCController(problem())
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
    ctrl = MPCController(problem(), solver_options={"ipopt.max_iter": 1}, u_init=[0.5, 1.0])
    step = ctrl.step(uc.X0, 0)
    assert step.info.status == "solver_failed" and step.info.fallback
    assert step.info.solver_status == "Maximum_Iterations_Exceeded"
    np.testing.assert_array_equal(step.u, [0.5, 1.0])
    assert step.info.iterations == 1


def test_fallback_plan_is_predicted_from_the_measured_state():
    ctrl = MPCController(problem())
    model = uc.true_model()
    first = ctrl.step(uc.X0, 0)
    x = model(uc.X0, first.u)[0] + np.array([0.05, -0.05, 0.1])  # a disturbed measurement
    _force_failure(ctrl)
    second = ctrl.step(x, 1)
    np.testing.assert_array_equal(second.info.predicted_states[0], x)
    np.testing.assert_allclose(second.info.predicted_states, model.rollout(x, inputs=second.info.predicted_inputs)[0], atol=1e-12)
