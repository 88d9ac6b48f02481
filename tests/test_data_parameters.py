"""The embedding's data as NLP parameters (issue 11: controllers see an update without a rebuild)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.base.symbolic_arrays import SymbolicArray
from pikempc.embedding.data_parameters import GROWTH, HEADROOM, DataParameters
from pikempc.mpc.codegen import find_compiler
from pikempc.models import unicycle as uc

KW = dict(kernel=pk.GaussianKernel(2.0), input_kernel=pk.GaussianKernel(10.0), regularization=1e-3)
X_TEST, R_TEST = np.array([0.1, 0.0, 0.5]), np.array([0.3, 0.2])


class _SubclassedGaussian(pk.GaussianKernel):
    """A Gaussian subclass: a product with it is not fused, so it takes the factors' arrays."""


class _NoArrays(pk.GaussianKernel):
    """A kernel without symbolic arrays (as a user kernel that defines only ``symbolic``)."""

    def symbolic_arrays(self, centres):
        return None

    def symbolic(self, centres, z):
        return pk.GaussianKernel(self.length_scale).symbolic(centres, z)


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(220, rng=3, current=-0.5)


def _emb(**kw):
    return pk.KernelEmbedding(uc.prior_model(), **{**KW, **kw})


def _padded(kernel, centres, extra_rows, z):
    """``kernel.symbolic_from`` on parameters padded by ``extra_rows`` zero rows, evaluated at ``z``."""
    arrays = kernel.symbolic_arrays(centres)
    params = DataParameters(arrays, ca.MX.sym, {"centres": centres.shape[0] + extra_rows})
    zs = ca.MX.sym("z", centres.shape[1])
    f = ca.Function("k", [zs, params.vector], [kernel.symbolic_from(params.symbols, zs)])
    return np.array(f(z, params.values(arrays))).ravel()


@pytest.mark.parametrize(
    "kernel",
    [pk.GaussianKernel([0.7, 1.3, 2.0]), pk.ProductKernel(pk.GaussianKernel(0.7), pk.GaussianKernel(2.0), split=2),
     pk.ProductKernel(_SubclassedGaussian(0.7), pk.GaussianKernel(2.0), split=2)],
)
@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_padded_arrays_give_the_kernel_on_the_real_rows(kernel, offset):
    rng = np.random.default_rng(0)
    centres = rng.standard_normal((9, 3)) + offset  # offset: centres far from the origin (the shifted form)
    z = centres[2] + 0.3 * rng.standard_normal(3)
    values = _padded(kernel, centres, 5, z)
    np.testing.assert_allclose(values[:9], kernel(centres, z[None, :]).ravel(), rtol=1e-10, atol=1e-13)
    assert np.all(np.isfinite(values[9:]))  # zero rows stay finite (their weights are zero)


def test_unfused_products_take_the_factors_arrays():
    kernel = pk.ProductKernel(_SubclassedGaussian(0.7), pk.GaussianKernel(2.0), split=2)
    assert sorted(kernel.symbolic_arrays(np.zeros((4, 3)))) == ["first.bias", "first.origin", "first.scaled", "second.bias", "second.origin", "second.scaled"]
    assert _NoArrays(1.0).symbolic_arrays(np.zeros((4, 3))) is None
    with pytest.raises(NotImplementedError, match="no symbolic_arrays form"):
        pk.blocks.kernel_base.Kernel.symbolic_from(_NoArrays(1.0), {}, ca.SX.sym("z", 3))


def test_parameter_values_follow_the_symbols_and_reject_another_structure():
    arrays = {"a": SymbolicArray(np.arange(6.0).reshape(3, 2), rows="n"), "q": SymbolicArray(np.eye(3) + 1, rows="n", cols="n"), "c": SymbolicArray([[7.0]])}
    params = DataParameters(arrays, ca.SX.sym, {"n": 5})
    assert params.capacity == {"n": 5} and params.size == 5 * 2 + 25 + 1
    values = params.values(arrays)
    f = ca.Function("f", [params.vector], list(params.symbols.values()))
    out = [np.array(v) for v in f(values)]
    np.testing.assert_array_equal(out[0][:3], arrays["a"].value)
    np.testing.assert_array_equal(out[0][3:], 0.0)
    np.testing.assert_array_equal(out[1][:3, :3], arrays["q"].value)
    assert out[1][3:].sum() == 0 and out[1][:, 3:].sum() == 0 and out[2].item() == 7.0
    bigger = {**arrays, "a": SymbolicArray(np.ones((6, 2)), rows="n"), "q": SymbolicArray(np.ones((6, 6)), rows="n", cols="n")}
    assert params.values(bigger) is None  # outgrew the capacity
    assert params.values({k: v for k, v in arrays.items() if k != "c"}) is None  # another structure
    assert params.values({**arrays, "c": SymbolicArray([[1.0, 2.0]])}) is None  # a fixed size changed
    with pytest.raises(ValueError, match="axis 'n' has 3 entries elsewhere, 4"):
        DataParameters({**arrays, "b": SymbolicArray(np.ones((4, 1)), rows="n")}, ca.SX.sym)


def _mpc(emb, **kw):
    problem = pk.MPCProblem(emb, horizon=4, stage_cost=pk.TrackingCost([0, 1]), input_box=uc.INPUT_BOX, **kw)
    return pk.MPCController(problem)


def _continuous(emb):
    return pk.ContinuousController(pk.ActionSetController(emb, actions=uc.action_set((4, 7)), cost=pk.TrackingCost([0, 1])), box=uc.INPUT_BOX)


CASES = {
    "window": dict(max_samples=60),
    "rank": dict(rank=40),
    "paper": dict(form="paper", max_samples=60),
    "support": dict(kernel=pk.GaussianKernel(6.0), input_kernel=pk.GaussianKernel(20.0), max_samples=60),
}


@pytest.mark.parametrize("case", list(CASES))
def test_controllers_take_updates_as_parameters_and_equal_fresh_ones(data, case):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(**CASES[case]).fit(X[:60], U[:60], Y[:60])
    chance = [pk.ChanceConstraint(pk.disk([1.0, 1.0], 0.2), delta=0.2)] if case == "support" else []
    mpc, cont = _mpc(emb, chance_constraints=chance), _continuous(emb)
    reference = np.tile(R_TEST, (4, 1))
    mpc.step(X_TEST, 0, reference), cont.step(X_TEST, 0, R_TEST)
    if case == "support":
        assert "support_quadratic" in mpc.transcription.data.symbols  # the fallback's data are parameters too
    for k in range(60, 90, 10):
        emb.update(X[k : k + 10], U[k : k + 10], Y[k : k + 10])
        mpc.step(X_TEST, 0, reference), cont.step(X_TEST, 0, R_TEST)
    assert mpc.n_builds == 1 and cont.n_builds == 1
    fresh_mpc, fresh_cont = _mpc(emb, chance_constraints=chance), _continuous(emb)
    mpc.reset()
    a, b = mpc.step(X_TEST, 0, reference), fresh_mpc.step(X_TEST, 0, reference)
    np.testing.assert_allclose(a.info.predicted_inputs, b.info.predicted_inputs, rtol=1e-6, atol=1e-8)
    assert a.info.cost == pytest.approx(b.info.cost, rel=1e-8)
    c, d = cont.step(X_TEST, 0, R_TEST), fresh_cont.step(X_TEST, 0, R_TEST)
    np.testing.assert_allclose(c.u, d.u, rtol=1e-6, atol=1e-8)
    assert c.info.cost == pytest.approx(emb.embed(pk.TrackingCost([0, 1]))(X_TEST[None], c.u[None], R_TEST)[0], rel=1e-8)


def test_a_growing_exact_embedding_rebuilds_geometrically(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(fallback=False).fit(X[:40], U[:40], Y[:40])
    mpc = _mpc(emb)
    reference = np.tile(R_TEST, (4, 1))
    mpc.step(X_TEST, 0, reference)
    assert mpc.transcription.data.capacity == {"features": 40}  # no bound: no spare room until it grows
    for k in range(40, 80):
        emb.update(X[k], U[k], Y[k])
        mpc.step(X_TEST, k, reference)
    first = int(np.ceil(GROWTH * 41)) + HEADROOM  # rebuilt at 41 samples, then again past this
    assert mpc.n_builds == 3 and mpc.transcription.data.capacity["features"] == int(np.ceil(GROWTH * (first + 1))) + HEADROOM


def test_a_kernel_without_arrays_rebuilds_and_stays_right(data):
    X, U, Y = data.X, data.U, data.Y
    kw = dict(kernel=_NoArrays(2.0), input_kernel=_NoArrays(10.0), fallback=False)
    emb = _emb(**kw).fit(X[:40], U[:40], Y[:40])
    mpc, cont = _mpc(emb), _continuous(emb)
    assert mpc.transcription.data is None and cont._data is None
    emb.update(X[40:60], U[40:60], Y[40:60])
    mpc.reset()
    a = mpc.step(X_TEST, 0, np.tile(R_TEST, (4, 1)))
    c = cont.step(X_TEST, 0, R_TEST)
    assert mpc.n_builds == 2 and cont.n_builds == 2
    fresh = _mpc(_emb(**kw).fit(X[:60], U[:60], Y[:60])).step(X_TEST, 0, np.tile(R_TEST, (4, 1)))
    np.testing.assert_allclose(a.info.predicted_inputs, fresh.info.predicted_inputs, rtol=1e-6, atol=1e-8)
    assert c.info.cost == pytest.approx(emb.embed(pk.TrackingCost([0, 1]))(X_TEST[None], c.u[None], R_TEST)[0], rel=1e-8)


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
def test_a_compiled_controller_takes_updates_without_recompiling(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(max_samples=60).fit(X[:60], U[:60], Y[:60])
    problem = pk.MPCProblem(emb, horizon=4, stage_cost=pk.TrackingCost([0, 1]), input_box=uc.INPUT_BOX)
    ctrl = pk.MPCController(problem, solver="rti", compile=True)
    compiled = ctrl._engine.compiled
    emb.update(X[60:80], U[60:80], Y[60:80])
    ctrl.reset()
    a = ctrl.step(X_TEST, 0, np.tile(R_TEST, (4, 1)))
    assert ctrl.n_builds == 1 and ctrl._engine.compiled is compiled
    b = pk.MPCController(pk.MPCProblem(emb, horizon=4, stage_cost=pk.TrackingCost([0, 1]), input_box=uc.INPUT_BOX), solver="rti", compile=False)
    np.testing.assert_allclose(a.info.predicted_inputs, b.step(X_TEST, 0, np.tile(R_TEST, (4, 1))).info.predicted_inputs, atol=1e-6)
