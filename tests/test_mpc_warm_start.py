"""The warm start shifts every per-step block of the solution: primal (inputs, states, slacks) and
multipliers (bounds, dynamics, rate, state-constraint and chance rows)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.mpc import ChanceConstraint, MPCController, MPCProblem, StateConstraint, disk
from pikempc.simulate import simulate

RATE = np.array([0.2, 3.0])
GOAL = np.array([[0.8, 0.0]])
X0 = np.array([-0.8, 0.05, np.pi / 2])


def stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


@pytest.fixture(scope="module")
def embedding():
    data = uc.sample_data(300, rng=11)
    # the paper form: the iteration counts of the docstrings were measured with it
    return pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3, form="paper").fit(data.X, data.U, data.Y)


def _problem(emb, soft_chance=True):
    """Soft state constraint, rate limits, a hard chance constraint (and a soft one)."""
    chances = [ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1, steps="all")]
    if soft_chance:
        chances.append(ChanceConstraint(disk([0.0, 0.0], 0.3), delta=0.1, steps="all", soft=True, penalty=1e2, name="soft_chance"))
    return MPCProblem(
        emb, horizon=6, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX, input_rate=RATE, reference=GOAL,
        state_constraints=[StateConstraint(lambda x: x[1] - 0.35, penalty=1e3)], chance_constraints=chances,
    )


@pytest.fixture(scope="module")
def problem(embedding):
    return _problem(embedding)


def _expected_shift(v, blocks):
    out = v.copy()
    for block, n in blocks:
        b = v[block].reshape(-1, n)
        out[block] = np.vstack([b[1:], b[-1:]]).ravel()
    return out


def test_blocks_cover_everything_and_shift_by_one_step(problem):
    tr = MPCController(problem).transcription
    for blocks, size in ((tr.w_blocks, tr.n_w), (tr.g_blocks, tr.n_g)):
        covered = np.concatenate([np.arange(size)[b] for b, _ in blocks])
        np.testing.assert_array_equal(np.sort(covered), np.arange(size))  # every entry, once
    assert len(tr.w_blocks) == 2 + 2 and len(tr.g_blocks) == 1 + 1 + 1 + 2  # U, X, 2 slacks | dyn, rate, state, 2 chance
    rng = np.random.default_rng(0)
    w, lam_x, lam_g = rng.normal(size=tr.n_w), rng.normal(size=tr.n_w), rng.normal(size=tr.n_g)
    np.testing.assert_array_equal(tr.shift_primal(w), _expected_shift(w, tr.w_blocks))
    sx, sg = tr.shift_duals(lam_x, lam_g)
    np.testing.assert_array_equal(sx, _expected_shift(lam_x, tr.w_blocks))
    np.testing.assert_array_equal(sg, _expected_shift(lam_g, tr.g_blocks))


def test_shifted_plan_moves_slacks_with_the_steps(problem):
    ctrl = MPCController(problem)
    ctrl.step(X0, 0)
    U, X, S = ctrl._plan
    U1, X1, S1 = ctrl._shifted((U, X, S))
    tr = ctrl.transcription
    np.testing.assert_array_equal(U1, np.vstack([U[1:], U[-1:]]))
    np.testing.assert_array_equal(X1[:-1], X[1:])
    np.testing.assert_allclose(X1[-1], np.asarray(problem.prediction.mean(X[-1], U[-1])).ravel(), rtol=1e-12)
    w = tr.pack(U, X, S)
    expected = _expected_shift(w, tr.w_blocks)[tr.slack_index]
    np.testing.assert_array_equal(S1, expected)


def _partial_shift(ctrl):
    """The earlier warm start: slacks unshifted, only input/state bounds and dynamics multipliers shifted."""
    tr = ctrl.transcription

    def shifted(plan):
        U, X, s = plan
        x_next = np.asarray(ctrl.problem.prediction.mean(X[-1], U[-1])).ravel()
        return np.vstack([U[1:], U[-1:]]), np.vstack([X[1:], x_next[None, :]]), s

    def shift_duals(lam_x, lam_g):
        lam_x, lam_g = lam_x.copy(), lam_g.copy()
        for block, n in ((tr.u_index, tr.n_u), (tr.x_index, tr.n_x)):
            v = lam_x[block]
            lam_x[block] = np.concatenate([v[n:], v[-n:]])
        v = lam_g[tr.dynamics_index]
        lam_g[tr.dynamics_index] = np.concatenate([v[tr.n_x :], v[-tr.n_x :]])
        return lam_x, lam_g

    ctrl._shifted = shifted
    tr.shift_duals = shift_duals
    return ctrl


def test_full_shift_needs_no_more_iterations_than_the_partial_one(embedding):
    """Measured: 401 iterations over 20 steps against 792 for the partial shift (which also fails
    one more step); asserted loosely."""
    problem = _problem(embedding, soft_chance=False)
    kw = dict(x0=X0, n_steps=20, reference=np.repeat(GOAL, 20, axis=0), disturbance=uc.disturbance, rng=4)
    full = simulate(uc.true_model(), MPCController(problem, solver="ipopt"), **kw)
    partial = simulate(uc.true_model(), _partial_shift(MPCController(problem, solver="ipopt")), **kw)
    its_full, its_partial = (sum(i.iterations for i in r.infos) for r in (full, partial))
    assert sum(full.fallback) <= sum(partial.fallback)
    assert its_full <= its_partial, (its_full, its_partial)
