r"""Eigenvalue clipping of a Hessian's diagonal blocks, as CasADi expressions for compiled QPs.

The real-time iteration makes each diagonal block :math:`B = V \Lambda V^\top` of the Lagrangian's
Hessian positive definite by raising its eigenvalues to a margin,
:math:`B + V \max(m - \Lambda, 0) V^\top`. :class:`~pikempc.mpc.rti.RealTimeIteration` does it in
NumPy (``eigh``); the compiled step needs it inside one CasADi Function. CasADi's own
``convexify`` (an iterative eigenvalue method with a convergence test; its default 200 iterations failed on
some of these blocks, which needed up to 10 000) took 0.37 ms for the ten
5 x 5 stage blocks of the unicycle at H = 10, M = 500, 40 % of a whole compiled QP; the cyclic
Jacobi method here, a fixed number of sweeps unrolled into scalar operations (SX) and mapped over
the blocks of one size, does the same in a few microseconds per block.

Jacobi rotations are orthogonal by construction, so :math:`V` is orthogonal to rounding after any
number of sweeps; the sweeps only decide how exactly :math:`\Lambda` is diagonal. The method
converges quadratically: :func:`jacobi_sweeps` sweeps reach the eigenvalues of ``eigh`` to about
1e-14 relative on blocks up to 12 x 12 (``tests/test_mpc_convexify.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

__all__ = ["jacobi_sweeps", "jacobi_clip_function", "clip_diagonal_blocks"]

def jacobi_sweeps(k: int) -> int:
    """Cyclic Jacobi sweeps (each rotates every off-diagonal pair once) for a k x k block: 6 up to 6 x 6, else 10 (measured on random, badly scaled and
    repeated-eigenvalue blocks: 6 sweeps reach 1e-14 relative at 6 x 6 but 4e-11 at 8 x 8, 8 sweeps 2e-15 at 12 x 12)."""
    return 6 if k <= 6 else 10


def _sign(a: ca.SX) -> ca.SX:
    return ca.if_else(a >= 0, 1.0, -1.0)


def jacobi_clip_function(k: int, margin: float, sweeps: int | None = None) -> ca.Function:
    """``B (k x k, symmetric) -> B + V max(margin - Lambda, 0) V^T``, an SX Function of scalar operations.

    Parameters
    ----------
    k : int
        Block size.
    margin : float
        Smallest eigenvalue of the result.
    sweeps : int, optional
        Cyclic Jacobi sweeps (default :func:`jacobi_sweeps`).

    Returns
    -------
    casadi.Function
        ``clip_k(B) -> C``, both dense k x k; only the lower triangle of ``B`` is read as its upper
        one (``B`` is symmetrised first).
    """
    sweeps = jacobi_sweeps(k) if sweeps is None else int(sweeps)
    B = ca.SX.sym("B", k, k)
    A = [[0.5 * (B[i, j] + B[j, i]) for j in range(k)] for i in range(k)]
    V = [[ca.SX(1.0 if i == j else 0.0) for j in range(k)] for i in range(k)]
    for _ in range(sweeps):
        for p in range(k - 1):
            for q in range(p + 1, k):
                # the rotation J (J_pp = J_qq = c, J_pq = s, J_qp = -s) with (J^T A J)_pq = 0
                a, b = A[q][q] - A[p][p], 2.0 * A[p][q]
                both_zero = ca.if_else(b == 0, 1.0, 0.0) * ca.if_else(a == 0, 1.0, 0.0)
                t = b / (a + _sign(a) * ca.hypot(a, b) + both_zero)  # hypot: no underflow of tiny b
                c = 1.0 / ca.sqrt(1.0 + t * t)
                s = t * c
                for r in range(k):  # A J, V J: columns p and q
                    A[r][p], A[r][q] = c * A[r][p] - s * A[r][q], s * A[r][p] + c * A[r][q]
                    V[r][p], V[r][q] = c * V[r][p] - s * V[r][q], s * V[r][p] + c * V[r][q]
                for r in range(k):  # J^T (A J): rows p and q
                    A[p][r], A[q][r] = c * A[p][r] - s * A[q][r], s * A[p][r] + c * A[q][r]
                A[p][q] = A[q][p] = ca.SX(0.0)
    raise_by = [ca.fmax(margin - A[i][i], 0.0) for i in range(k)]
    Vm = ca.vertcat(*[ca.horzcat(*row) for row in V])
    C = ca.vertcat(*[ca.horzcat(*[0.5 * (B[i, j] + B[j, i]) for j in range(k)]) for i in range(k)])
    C = C + ca.mtimes(Vm * ca.repmat(ca.horzcat(*raise_by), k, 1), Vm.T)
    return ca.Function(f"clip_{k}", [B], [C], ["B"], ["C"])


def clip_diagonal_blocks(H: ca.MX, blocks: Sequence[np.ndarray], margin: float) -> ca.MX:
    """``H`` (MX, nonzero only on the dense diagonal ``blocks``, index arrays that partition its rows)
    with every block's eigenvalues raised to ``margin`` (:func:`jacobi_clip_function`, one mapped
    call per block size). Returns an MX of ``H``'s shape on the blocks' dense sparsity."""
    n = H.size1()
    out = ca.MX(n, n)
    for k in sorted({b.size for b in blocks}):
        same = [b for b in blocks if b.size == k]
        stacked = ca.horzcat(*[H[b.tolist(), b.tolist()] for b in same])  # k x (k * n_blocks)
        clipped = jacobi_clip_function(k, margin).map(len(same))(stacked)
        for i, b in enumerate(same):
            out[b.tolist(), b.tolist()] = clipped[:, i * k : (i + 1) * k]
    return out
