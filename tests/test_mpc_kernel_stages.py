"""The closed-form Gaussian-kernel part of the compiled RTI's QP data (pikempc.mpc.kernel_stages)
against CasADi's automatic derivatives of the same expressions."""

import pickle
import warnings

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.mpc import MPCController, MPCProblem
from pikempc.mpc.codegen import compile_sources, find_compiler
from pikempc.mpc.codegen import compiled_qp_data
from pikempc.mpc.kernel_stages import STAGE_FLAGS, GaussianStages, stage_source
from pikempc.models import unicycle as uc

needs_compiler = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


class _Subclassed(pk.GaussianKernel):
    """A Gaussian subclass (it may override evaluate): its products are not fused."""


def _stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def _problem(H=4, **kw):
    data = uc.sample_data(60, rng=5)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), **{"kernel": pk.GaussianKernel(0.75), "regularization": 1e-3, **kw}).fit(data.X, data.U, data.Y)
    return MPCProblem(emb, horizon=H, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX)


@needs_compiler
@pytest.mark.parametrize("n, d, nx, H, r", [(40, 5, 3, 4, 0), (7, 2, 1, 3, 0), (30, 4, 2, 1, 0), (40, 5, 3, 4, 6), (9, 2, 1, 2, 3)])
@pytest.mark.parametrize("flags", [STAGE_FLAGS, ("-O0",)])
def test_stage_loops_equal_automatic_derivatives(n, d, nx, H, r, flags):
    """Gaussian features, shrunk by a support s = k_L^T Q k_L on landmarks with their own offset when r > 0."""
    rng = np.random.default_rng(n + d + r)
    C, coef = rng.standard_normal((n, d)), rng.standard_normal((n, nx))
    b = -0.5 * np.sum(C**2, axis=1) + rng.uniform(-1, 0, n)
    V, Lam = 0.7 * rng.standard_normal((d, H)), rng.standard_normal((nx, H))
    CS, R = rng.standard_normal((r, d)), rng.standard_normal((r, r))
    BS, Q, shift = -0.5 * np.sum(CS**2, axis=1), 0.3 * (R + R.T), 0.2 * rng.standard_normal((d, 1))
    support = [V - shift, CS, BS, Q] if r else []
    name = f"test_stages_{n}_{d}_{nx}_{H}_{r}"
    kernel = compile_sources(name, ((stage_source(name, n, d, nx, H, r), flags),), compiler=find_compiler())
    M, J, HL = (np.asarray(o) for o in kernel(V, Lam, C, b, coef, *support))
    v, lam = ca.MX.sym("v", d), ca.MX.sym("lam", nx)
    mean = ca.mtimes(coef.T, ca.exp(ca.mtimes(ca.DM(C), v) + ca.DM(b) - 0.5 * ca.sumsqr(v)))
    if r:
        vs = v - ca.DM(shift)
        kl = ca.exp(ca.mtimes(ca.DM(CS), vs) + ca.DM(BS) - 0.5 * ca.sumsqr(vs))
        mean = mean * ca.bilin(ca.DM(Q), kl, kl)
    truth = ca.Function("truth", [v, lam], [mean, ca.jacobian(mean, v), ca.hessian(ca.dot(lam, mean), v)[0]])
    for k in range(H):
        m, jac, hess = (np.asarray(o) for o in truth(V[:, k], Lam[:, k]))
        np.testing.assert_allclose(M[:, k], m.ravel(), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(J[:, k].reshape(d, nx).T, jac, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(HL[:, k].reshape(d, d).T, hess, rtol=1e-11, atol=1e-12)


@needs_compiler
@pytest.mark.parametrize("kw", [{}, {"rank": 20}, {"max_samples": 40, "fallback": False}, {"input_kernel": pk.GaussianKernel(5.0)},
                                {"max_samples": 40}, {"fallback": True, "rank": 20}])
def test_qp_data_equal_casadis_on_pike_embeddings(kw):
    """Exact, low rank, a window, a product kernel (fused), and with the fallback's support: the QP
    data of the whole NLP, at plans the check did not use."""
    ctrl = MPCController(_problem(**kw), solver="rti", compile=False)
    rti, tr = ctrl._engine.iteration, ctrl.transcription
    assert GaussianStages.of(tr) is not None
    data, first, sources = compiled_qp_data(rti, find_compiler())
    rng = np.random.default_rng(1)
    for _ in range(3):
        x0 = uc.X0 + rng.uniform(-0.5, 0.5, 3)
        p = tr.parameters(x0, rng.uniform(-1, 1, (tr.H, 2)), None)
        w = tr.pack(rng.uniform([0.2, -10], [1.5, 10], (tr.H, 2)), x0 + rng.uniform(-0.3, 0.3, (tr.H, 3)))
        lam = rng.standard_normal(tr.n_g)
        for fast, truth in zip(data(w, p, lam), rti.data(w, p, lam)):
            np.testing.assert_allclose(np.asarray(ca.densify(fast)), np.asarray(ca.densify(truth)), rtol=1e-10, atol=1e-12)
        for fast, truth in zip(first(w, p), rti.first_order(w, p)):
            np.testing.assert_allclose(np.asarray(ca.densify(fast)), np.asarray(ca.densify(truth)), rtol=1e-10, atol=1e-12)
    assert sources and "pikempc_gauss" in sources[0][0]


def test_other_forms_keep_casadis_derivatives():
    support = MPCController(_problem(max_samples=40), solver="rti", compile=False).transcription  # a window: the fallback's support
    assert "support_quadratic" in support.data.symbols and GaussianStages.of(support).r > 0
    unfused = MPCController(_problem(kernel=_Subclassed(0.75)), solver="rti", compile=False).transcription
    assert unfused.data is not None and GaussianStages.of(unfused) is None  # a Gaussian subclass: not fused, its factors' arrays
    model = MPCProblem(uc.prior_model(), horizon=4, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX)
    assert GaussianStages.of(MPCController(model, solver="rti", compile=False).transcription) is None  # no embedding
    tr = MPCController(_problem(), solver="rti", compile=False).transcription
    with ca.global_pickle_context():
        blob = pickle.dumps(tr)
    with ca.global_unpickle_context():
        copied = pickle.loads(blob)
    assert GaussianStages.of(tr) is not None and GaussianStages.of(copied) is None  # its NLP calls Functions: no data symbols in it
    assert GaussianStages.of(pk.mpc.Transcription(_problem(), symbolic="SX")) is None


@needs_compiler
def test_compiled_controller_uses_the_loops_and_a_mismatch_falls_back(monkeypatch):
    problem = _problem(H=5)
    ctrl = MPCController(problem, solver="rti", compile=True)
    assert ctrl._engine.closed_form_kernel
    monkeypatch.setattr(GaussianStages, "check", lambda self, fast, reference, rtol=1e-9: False)
    with pytest.warns(RuntimeWarning, match="do not match"):
        other = MPCController(problem, solver="rti", compile=True)
    assert not other._engine.closed_form_kernel
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        runs = [pk.simulate(uc.true_model(), c, uc.X0, 5, reference=uc.target(10), disturbance=uc.disturbance, rng=2) for c in (ctrl, other)]
    # (the closed loop amplifies rounding: 1e-10 after two steps, 1e-4 after eight, compiled or not)
    np.testing.assert_allclose(runs[0].inputs, runs[1].inputs, atol=1e-7)


@needs_compiler
def test_a_compiler_without_the_vector_flags_compiles_the_loops_plainly(monkeypatch):
    import pikempc.mpc.codegen as codegen

    monkeypatch.setattr(codegen, "STAGE_FLAGS", ("-fno-such-flag-for-pikempc",))
    ctrl = MPCController(_problem(H=3), solver="rti", compile=False)
    _, _, sources = compiled_qp_data(ctrl._engine.iteration, find_compiler())
    assert sources[0][1] == codegen.COMPILE_FLAGS
