"""Closed-loop simulator: bookkeeping, reproducibility, references, disturbances, bad input, plot."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control import ControllerBase, ControlStep, StepInfo

COST = pk.TrackingCost([0, 1])


def integrator():
    return pk.DiscreteModel.from_function(lambda x, u, p: x + 0.1 * u + p["w"], 1, 1, {"w": 0.0}, dt=0.1)


class Proportional(ControllerBase):
    """u = k (z - x): a controller written against the protocol only."""

    n_states, n_inputs, n_reference = 1, 1, 1

    def __init__(self, gain=2.0):
        self.gain = gain

    def _step(self, x, t, reference):
        u = self.gain * (reference - x)
        return ControlStep(u, StepInfo("optimal", float(u @ u), 0.0))


class Window(Proportional):
    reference_horizon = 3

    def _step(self, x, t, reference):
        assert reference.shape == (3, 1)
        self.seen.append(reference[:, 0].copy())
        return super()._step(x, t, reference[0])


def test_matches_manual_rollout():
    plant = integrator()
    ref = np.linspace(0, 1, 7)[:, None]
    res = pk.simulate(plant, Proportional(), [0.5], 7, reference=ref, stage_cost=lambda x, z: float((x - z) @ (x - z)))
    x = 0.5
    for k in range(7):
        u = 2.0 * (ref[k, 0] - x)
        assert res.inputs[k, 0] == pytest.approx(u)
        x = x + 0.1 * u
        assert res.states[k + 1, 0] == pytest.approx(x)
        assert res.stage_costs[k] == pytest.approx((x - ref[k, 0]) ** 2)
    np.testing.assert_allclose(res.time, 0.1 * np.arange(8))
    np.testing.assert_allclose(res.tracking_errors(), res.stage_costs)
    np.testing.assert_array_equal(res.references, ref)
    assert res.status == ("optimal",) * 7 and not res.fallback.any()
    assert res.step_times.shape == (7,) and np.all(res.step_times > 0)
    assert res.control_time == pytest.approx(res.step_times.sum())
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.states = None


def test_disturbance_callable_array_and_callable_reference():
    plant = integrator()
    w = np.array([[0.1], [0.2], [0.3]])
    res = pk.simulate(plant, Proportional(0.0), [0.0], 3, reference=lambda k: [1.0], disturbance=w)
    np.testing.assert_allclose(res.states[:, 0], [0.0, 0.1, 0.3, 0.6])
    np.testing.assert_array_equal(res.parameters, w)
    res = pk.simulate(plant, Proportional(0.0), [0.0], 4, reference=np.ones((4, 1)), disturbance=lambda g: g.exponential(0.1, 1), rng=5)
    expected = np.random.default_rng(5).exponential(0.1, size=(4, 1))
    np.testing.assert_allclose(res.parameters, expected)


def test_reference_window_for_horizon_controllers():
    ctrl = Window()
    ctrl.seen = []
    ref = np.arange(4.0)[:, None]
    pk.simulate(integrator(), ctrl, [0.0], 4, reference=ref)
    np.testing.assert_array_equal(ctrl.seen[0], [0, 1, 2])
    np.testing.assert_array_equal(ctrl.seen[-1], [3, 3, 3])  # the last row repeated past the end


@pytest.fixture(scope="module")
def pike_controller():
    data = uc.sample_data(150, rng=2)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)
    return pk.ActionSetController(emb, actions=uc.action_set((5, 11)), cost=COST)


def test_seeded_closed_loops_are_reproducible(pike_controller):
    plant, ref = uc.true_model(), uc.target(15)
    runs = [pk.simulate(plant, pike_controller, uc.X0, 15, reference=ref, disturbance=uc.disturbance, rng=s) for s in (3, 3, 4)]
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
    np.testing.assert_array_equal(runs[0].inputs, runs[1].inputs)
    np.testing.assert_array_equal(runs[0].parameters, runs[1].parameters)
    assert not np.array_equal(runs[0].states, runs[2].states)
    gen = np.random.default_rng(9)
    a = pk.simulate(plant, pike_controller, uc.X0, 5, reference=ref, disturbance=uc.disturbance, rng=gen)
    b = pk.simulate(plant, pike_controller, uc.X0, 5, reference=ref, disturbance=uc.disturbance, rng=np.random.default_rng(9))
    np.testing.assert_array_equal(a.states, b.states)


def test_randomised_lp_policy_reproducible_with_its_rng(pike_controller):
    emb = pike_controller.values.embedding
    chance = pk.chance_constraint(lambda Y: Y[:, 1] > 0.3, 0.2)
    runs = []
    for _ in range(2):
        ctrl = pk.ActionSetController(emb, actions=pike_controller.actions, cost=COST, constraints=[chance], rng=1)
        runs.append(pk.simulate(uc.true_model(), ctrl, uc.X0, 10, reference=uc.target(10), disturbance=uc.disturbance, rng=0))
    np.testing.assert_array_equal(runs[0].states, runs[1].states)


def test_bad_input(pike_controller):
    plant, ref = uc.true_model(), uc.target(5)
    with pytest.raises(pk.ShapeError, match=r"reference: expected an array of shape \(5, 2\)"):
        pk.simulate(plant, pike_controller, uc.X0, 5, reference=ref[:, :1])
    with pytest.raises(pk.ShapeError, match=r"reference: expected an array of shape \(5, 2\)"):
        pk.simulate(plant, pike_controller, uc.X0, 5, reference=ref[:3])
    with pytest.raises(pk.ShapeError, match="got None"):
        pk.simulate(plant, pike_controller, uc.X0, 5)
    with pytest.raises(pk.NonFiniteError, match="x0"):
        pk.simulate(plant, pike_controller, [np.nan, 0, 0], 5, reference=ref)
    with pytest.raises(pk.ShapeError, match="disturbance"):
        pk.simulate(plant, pike_controller, uc.X0, 5, reference=ref, disturbance=lambda g: g.exponential(0.1, 2), rng=0)
    with pytest.raises(TypeError, match="unexpected keyword"):
        pk.simulate(plant, pike_controller, uc.X0, 5, reference=ref, seed=0)
    with pytest.raises(TypeError, match="DiscreteModel"):
        pk.simulate("plant", pike_controller, uc.X0, 5, reference=ref)
    with pytest.raises(pk.ShapeError, match="inputs"):
        pk.simulate(integrator(), pike_controller, [0.0], 5, reference=ref)
    with pytest.raises(pk.ValidationError, match="n_steps"):
        pk.simulate(plant, pike_controller, uc.X0, -1, reference=ref)

    class Broken(Proportional):
        def _step(self, x, t, reference):
            return ControlStep(np.array([np.nan]), StepInfo("optimal", 0.0, 0.0))

    with pytest.raises(pk.NonFiniteError, match="non-finite input"):
        pk.simulate(integrator(), Broken(), [0.0], 2, reference=np.zeros((2, 1)))


def test_plot(pike_controller):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pikempc.plotting import plot_planar_tracking

    ref = uc.target(8)
    res = pk.simulate(uc.true_model(), pike_controller, uc.X0, 8, reference=ref, disturbance=uc.disturbance, rng=0)
    fig = res.plot(label="pike")
    assert len(fig.axes) == 5  # states, inputs, cost, step time and the data support of the embedding
    fig2 = plot_planar_tracking({"pike": res}, ref, data=pike_controller.values.embedding.X_, region=(-1.2, 1.2, -1.2, 1.2))
    assert len(fig2.axes) == 2
    plt.close("all")


def test_controllers_satisfy_the_protocol(pike_controller):
    from pikempc.control import Controller

    cont = pk.ContinuousController(pike_controller, box=uc.INPUT_BOX, solver="sqpmethod")
    greedy = pk.greedy_controller(uc.prior_model(), actions=pike_controller.actions, cost=COST)
    for ctrl in (pike_controller, cont, greedy, Proportional()):
        assert isinstance(ctrl, Controller)
        assert ctrl.reference_horizon is None
    step = cont.step(uc.X0, 0, [-1.0, 0.5])
    np.testing.assert_array_equal(cont(uc.X0, 0, [-1.0, 0.5]), step.u)
    assert cont.last_info is not None
    cont.reset()
    assert cont.last_info is None and pike_controller.last_info is None
    res = pk.simulate(uc.true_model(), cont, uc.X0, 6, reference=uc.target(6), disturbance=uc.disturbance, rng=0)
    assert res.inputs.shape == (6, 2) and np.all(uc.INPUT_BOX.contains(res.inputs))
    assert all(isinstance(info.details["iterations"], int) for info in res.infos)


def test_tracking_errors_function_and_method_agree():
    states = np.array([[0.0, 0.0, 9.0], [1.0, 2.0, 9.0], [3.0, -1.0, 9.0]])
    refs = np.array([[1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(pk.tracking_errors(states, refs), [4.0, 10.0])
    np.testing.assert_allclose(pk.tracking_errors(states, refs, (0, 2)), [0.0 + 81.0, 9.0 + 81.0])
    res = pk.simulate(integrator(), Proportional(), [0.5], 4, reference=np.ones((4, 1)))
    np.testing.assert_array_equal(res.tracking_errors(), pk.tracking_errors(res.states, res.references))
    with pytest.raises(pk.ShapeError, match="expected shapes"):
        pk.tracking_errors(states, refs[:1])
    with pytest.raises(pk.ShapeError, match="indices"):
        pk.tracking_errors(states, refs, (0,))
    with pytest.raises(pk.ShapeError, match="indices"):
        pk.tracking_errors(states, refs, (0, 3))
