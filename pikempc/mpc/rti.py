r"""The real-time iteration (RTI): one SQP step of the MPC NLP per control step.

At the linearisation point :math:`(\bar w, \bar\lambda)` (the previous solution shifted by one
step and its shifted multipliers) the QP

.. math:: \min_{d}\ \tfrac12 d^\top \mathcal H d + \nabla f(\bar w)^\top d
          \quad\text{s.t.}\quad lbg - g(\bar w) \le \nabla g(\bar w)\, d \le ubg - g(\bar w),\quad
          lbw - \bar w \le d \le ubw - \bar w

is solved once and the full step taken: :math:`w = \bar w + d`, the QP's multipliers the new
:math:`\lambda`. :math:`\mathcal H` is the Hessian of the Lagrangian
:math:`f + \bar\lambda^\top g` made positive definite by eigenvalue clipping on each of its
diagonal blocks (found once from its sparsity: in multiple shooting one block per stage), so the
clipped matrix keeps the block sparsity. A fixed point (:math:`d = 0`) is a KKT point of the NLP,
so repeated iterations at one state converge to the NLP's solution (locally).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..base.errors import ValidationError
from ..control.solvers import QPBackend, SolverOutcome
from .stages import StageOrder
from .transcription import Transcription, column

__all__ = ["RealTimeIteration", "HESSIANS"]

#: The QP Hessians: ``"exact"``, the Lagrangian's; ``"gauss-newton"``, the objective's alone (the
#: dynamics' and constraints' curvature dropped: with stage costs quadratic in the states and inputs,
#: the Gauss-Newton Hessian of multiple shooting), which costs one stage's second derivatives of the
#: embedding instead of H. Measured (unicycle, PIKE at M = 500 with lambda = 1e-3, H = 10, a cold
#: start from the action seed): the exact Hessian's iterations converge (dynamics residual 3e-5 after 10 QPs, 3e-10
#: after 20), the Gauss-Newton ones do not (1e-2 after 40, for margins 1e-5 to 1e-3), while a
#: Gauss-Newton QP costs about 0.7 of an exact one; in closed loop (``examples/benchmark_mpc.py``)
#: they tracked 18-31 % worse than IPOPT after the first 5 steps with lambda = 1e-3, and 43 % worse
#: with lambda by leave-one-out, where PIKE's exact-Hessian RTI beats its prior and this does not.
HESSIANS = ("exact", "gauss-newton")


class RealTimeIteration:
    """The QP of the MPC NLP at a point, built once, and one SQP step from any point.

    Parameters
    ----------
    transcription : Transcription
    qp : QPBackend
        The QP solver (with ``qp.stagewise`` the QP is posed in stage order, HPIPM's).
    qp_options : dict, optional
        Options of the ``conic`` plugin, merged over the backend's quiet options.
    convexify_margin : float, default 1e-7
        Smallest eigenvalue of every diagonal block of the Hessian.
    hessian : {"exact", "gauss-newton"}, default "exact"
        The Hessian of the Lagrangian ``f + lam^T g``, or of the objective ``f`` alone (:data:`HESSIANS`).
    """

    def __init__(
        self, transcription: Transcription, qp: QPBackend, *, qp_options: dict[str, Any] | None = None, convexify_margin: float = 1e-7,
        hessian: str = "exact",
    ) -> None:
        margin = float(convexify_margin)
        if not np.isfinite(margin) or margin <= 0:
            raise ValidationError(f"convexify_margin: expected a positive number, got {convexify_margin!r}")
        if hessian not in HESSIANS:
            raise ValidationError(f"hessian: expected one of {list(HESSIANS)}, got {hessian!r}")
        self.margin, self.hessian = margin, hessian
        self.transcription = tr = transcription
        self.order = StageOrder(tr, negate_gaps=True) if qp.stagewise else None
        nlp = tr.nlp if self.order is None else self.order.nlp(tr.nlp)
        w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam = type(w).sym("lam_g", g.numel())
        hess = ca.hessian(f + ca.dot(lam, g) if hessian == "exact" else f, w)[0]
        jac = ca.jacobian(g, w)
        n = w.numel()
        rows, cols = hess.sparsity().get_triplet()
        pattern = csr_matrix((np.ones(len(rows) + n), (np.r_[rows, np.arange(n)], np.r_[cols, np.arange(n)])), shape=(n, n))
        n_blocks, labels = connected_components(pattern, directed=False)
        self.blocks = [np.flatnonzero(labels == b) for b in range(n_blocks)]
        #: per block size k: index arrays (n_blocks, k, k) of the rows and columns of those blocks
        self._groups = []
        for k in sorted({b.size for b in self.blocks}):
            same = np.stack([b for b in self.blocks if b.size == k])
            self._groups.append((same[:, :, None].repeat(k, axis=2), same[:, None, :].repeat(k, axis=1)))
        dense_rows = np.concatenate([np.repeat(b, b.size) for b in self.blocks])
        dense_cols = np.concatenate([np.tile(b, b.size) for b in self.blocks])
        self.h_sparsity = ca.Sparsity.triplet(n, n, dense_rows.tolist(), dense_cols.tolist())
        self._h_rows, self._h_cols = (np.asarray(v) for v in self.h_sparsity.get_triplet())
        # common subexpressions (e.g. the transposed data matrices of every stage's derivatives) once:
        # measured, the compiled QP data 0.30 -> 0.28 ms, in CasADi's virtual machine 0.39 -> 0.32 ms
        self.data = ca.Function("rti_qp_data", [w, p, lam], ca.cse([hess, ca.gradient(f, w), jac, g]), ["w", "p", "lam_g"], ["H", "grad_f", "A", "g"])
        #: ``(w, p) -> (grad_f, A, g)``: the QP data but its Hessian, for QPs that reuse one.
        self.first_order = ca.Function("rti_qp_first_order", [w, p], ca.cse([ca.gradient(f, w), jac, g]), ["w", "p"], ["grad_f", "A", "g"])
        #: The convexified Hessian (a DM of :attr:`h_sparsity`) of the last :meth:`step`.
        self.last_hessian: ca.DM | None = None
        self.qp = qp
        #: The sparsity of the QP's constraint Jacobian (of ``g``).
        self.a_sparsity = jac.sparsity()
        self.solver = qp.build("rti_qp", self.h_sparsity, self.a_sparsity, qp.options({**self._structure(), **(qp_options or {})}))

    def _structure(self) -> dict[str, Any]:
        if self.order is None:
            return {}
        o = self.order.options()
        if o["nu"][-1]:
            raise ValidationError(
                f"qpsol: {self.qp.name!r} takes no controls on the last stage, but the exact-penalty rows of x_H add {o['nu'][-1]} "
                "slacks there (state constraints are exact-penalty slacks by default); use another qpsol (the default 'daqp') "
                "or hard=True"
            )
        return {"N": o["N"], "nx": o["nx"], "nu": o["nu"], "ng": o["ng"]}

    def convexify(self, hessian: np.ndarray) -> np.ndarray:
        """The Hessian with every diagonal block's eigenvalues clipped at ``convexify_margin``
        (one batched ``eigh`` per block size)."""
        out = np.zeros_like(hessian)
        for rows, cols in self._groups:
            block = hessian[rows, cols]  # (n_blocks, k, k)
            values, vectors = np.linalg.eigh(0.5 * (block + np.swapaxes(block, 1, 2)))
            out[rows, cols] = (vectors * np.maximum(values, self.margin)[:, None, :]) @ np.swapaxes(vectors, 1, 2)
        return out

    def step(
        self, w: np.ndarray, lam_g: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
        hessian: ca.DM | None = None,
    ) -> SolverOutcome:
        """One SQP step from ``w`` with multipliers ``lam_g`` (all flat arrays in the transcription's order);
        ``hessian``: a previous step's :attr:`last_hessian` instead of the one at ``w``.

        Returns
        -------
        SolverOutcome
            ``x = w + d`` and the QP's multipliers (in the transcription's order); ``success`` False
            when the QP solver fails or its step is not finite.
        """
        args = {"x0": w, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg, "lam_g0": lam_g}
        if self.order is not None:
            args = self.order.to_stage(**args)
        w_s, lam_s = np.asarray(args["x0"], dtype=float), np.asarray(args["lam_g0"], dtype=float)
        try:
            if hessian is None:
                H, grad, A, g = self.data(column(w_s), column(p), column(lam_s))
                H = self.convexify(np.asarray(H.full()))
                hessian = ca.DM(self.h_sparsity, H[self._h_rows, self._h_cols])
            else:
                grad, A, g = self.first_order(column(w_s), column(p))
        except RuntimeError as exc:
            return SolverOutcome(False, f"qp data: {exc}", 0)
        g = np.asarray(g.full()).ravel()
        h = self.last_hessian = hessian
        out = self.qp.solve(
            self.solver, h=h, g=grad, a=A, lba=column(args["lbg"] - g), uba=column(args["ubg"] - g),
            lbx=column(args["lbx"] - w_s), ubx=column(args["ubx"] - w_s),
        )
        if not out.success or out.x is None or not np.all(np.isfinite(out.x)):
            return SolverOutcome(False, f"{self.qp.name}: {out.status}", out.iterations)
        x, lam_x, lam_gn = w_s + out.x, out.lam_x, out.lam_g
        if self.order is not None:
            x, lam_x, lam_gn = self.order.w_back(x), self.order.w_back(lam_x), self.order.g_back(lam_gn)
        return SolverOutcome(True, f"{self.qp.name}: {out.status}", 1, x=x, lam_x=lam_x, lam_g=lam_gn)
