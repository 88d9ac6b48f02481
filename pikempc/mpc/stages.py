r"""The stage-wise ordering of the MPC NLP that structure-exploiting solvers (fatrop, HPIPM) need.

Stage ``k`` (0..H) holds the state :math:`x_k` (none at stage 0: :math:`x_0` is a parameter),
then its "controls": the input :math:`u_k` (none at stage H) and the slacks of the soft rows of
stage ``k``. Constraints are ordered ``gap_0, path_0, gap_1, path_1, ..., path_H`` with the gap
``gap_k = x_{k+1} - f(x_k, u_k)`` (the transcription's dynamics rows; fatrop wants :math:`+I` on
:math:`x_{k+1}`, ``negate_gaps=True`` gives :math:`-I`, HPIPM's convention). A path row of stage ``k`` may only depend on stage-``k``
variables; a row that couples stages (the input-rate rows :math:`u_k - u_{k-1}`) has no place in
this structure and is a :class:`~pikempc.ValidationError`.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import ValidationError
from .transcription import Transcription

__all__ = ["StageOrder"]


class StageOrder:
    """The permutation of ``w`` and ``g`` into stage order, and the maps to and from it.

    Parameters
    ----------
    transcription : Transcription
    negate_gaps : bool, default False
        Order ``f(x_k, u_k) - x_{k+1}`` instead (signs undone on the multipliers).

    Attributes
    ----------
    nx, nu, ng : list of int
        Per stage 0..H: states, controls (inputs and slacks) and path rows.
    w_order, g_order : ndarray of int
        Entry ``i`` of the ordered ``w`` (``g``) is entry ``w_order[i]`` (``g_order[i]``) of the original.
    g_sign : ndarray
        +1, or -1 on the dynamics rows with ``negate_gaps``, in the ordered ``g``.
    """

    def __init__(self, transcription: Transcription, *, negate_gaps: bool = False) -> None:
        tr = transcription
        H, n_x, n_u = tr.H, tr.n_x, tr.n_u
        w_stage = np.full(tr.n_w, -1)
        w_stage[tr.u_index] = np.repeat(np.arange(H), n_u)
        w_stage[tr.x_index] = np.repeat(np.arange(1, H + 1), n_x)
        sparsity = ca.jacobian(tr.nlp["g"], tr.nlp["x"]).sparsity()
        rows_of = [[] for _ in range(tr.n_g)]
        for r, c in zip(*sparsity.get_triplet()):
            rows_of[r].append(c)
        dyn = np.zeros(tr.n_g, dtype=bool)
        dyn[tr.dynamics_index] = True
        g_stage = np.zeros(tr.n_g, dtype=int)
        g_stage[tr.dynamics_index] = np.repeat(np.arange(H), n_x)
        for r in np.flatnonzero(~dyn):
            stages = {int(w_stage[c]) for c in rows_of[r] if w_stage[c] >= 0}
            if len(stages) > 1:
                what = "the input-rate rows u_k - u_{k-1}" if tr.rate_first_index is not None else f"constraint row {r}"
                raise ValidationError(
                    f"solver: a stage-wise solver needs every constraint on one stage, but {what} couple stages "
                    f"{sorted(stages)}; use solver='ipopt' or 'rti', or drop input_rate"
                )
            g_stage[r] = stages.pop() if stages else 0
            for c in rows_of[r]:
                if w_stage[c] < 0:  # a slack: it lives on the stage of its row
                    w_stage[c] = g_stage[r]
        w_stage[w_stage < 0] = H  # an unused slack (never happens for the transcription's rows)
        is_state = np.zeros(tr.n_w, dtype=bool)
        is_state[tr.x_index] = True
        w_order, g_order, nx, nu, ng = [], [], [], [], []
        for k in range(H + 1):
            states = np.flatnonzero((w_stage == k) & is_state)
            controls = np.flatnonzero((w_stage == k) & ~is_state)
            w_order += [states, controls]
            nx.append(states.size)
            nu.append(controls.size)
            path = np.flatnonzero((g_stage == k) & ~dyn)
            g_order += [np.flatnonzero((g_stage == k) & dyn), path] if k < H else [path]
            ng.append(path.size)
        self.H = H
        self.nx, self.nu, self.ng = nx, nu, ng
        self.w_order = np.concatenate(w_order).astype(int)
        self.g_order = np.concatenate(g_order).astype(int)
        self.g_sign = np.where(dyn[self.g_order] & bool(negate_gaps), -1.0, 1.0)
        self.w_inverse = np.argsort(self.w_order)
        self.g_inverse = np.argsort(self.g_order)

    def nlp(self, nlp: dict[str, Any]) -> dict[str, Any]:
        """The NLP with ``x`` and ``g`` in stage order (the same SX graph; an MX graph called on a new
        symbol in stage order, since MX decision variables must be purely symbolic)."""
        w = nlp["x"]
        g = nlp["g"]
        if isinstance(w, ca.MX):
            x = ca.MX.sym("w_stage", w.numel())
            original = ca.vertcat(*[x[int(j)] for j in np.argsort(self.w_order)])
            f, g = ca.Function("nlp_original", [w, nlp["p"]], [nlp["f"], g])(original, nlp["p"])
            nlp = {**nlp, "f": f}
        else:
            x = ca.vertcat(*[w[int(i)] for i in self.w_order])
        g_new = ca.vertcat(*[float(s) * g[int(i)] for i, s in zip(self.g_order, self.g_sign)])
        return {**nlp, "x": x, "g": g_new}

    def options(self) -> dict[str, Any]:
        """The manual structure options ``{"structure_detection", "N", "nx", "nu", "ng"}``."""
        return {"structure_detection": "manual", "N": self.H, "nx": list(self.nx), "nu": list(self.nu), "ng": list(self.ng)}

    # ---------------------------------------------------------------- numeric maps
    def to_stage(self, x0: Any = None, lbx: Any = None, ubx: Any = None, lbg: Any = None, ubg: Any = None,
                 lam_x0: Any = None, lam_g0: Any = None, **rest: Any) -> dict[str, Any]:
        """Solver inputs (flat arrays in the original order) reordered; ``p`` passes through."""
        out = dict(rest)
        for key, v in (("x0", x0), ("lbx", lbx), ("ubx", ubx), ("lam_x0", lam_x0)):
            if v is not None:
                out[key] = _flat(v)[self.w_order]
        if lbg is not None:
            lo, hi = _flat(lbg)[self.g_order], _flat(ubg)[self.g_order]
            neg = self.g_sign < 0
            out["lbg"], out["ubg"] = np.where(neg, -hi, lo), np.where(neg, -lo, hi)
        if lam_g0 is not None:
            out["lam_g0"] = self.g_sign * _flat(lam_g0)[self.g_order]
        return out

    def w_back(self, v: np.ndarray | None) -> np.ndarray | None:
        """A vector of ``w`` (primal or bound multipliers) from stage order back to the original order."""
        return None if v is None else np.asarray(v).ravel()[self.w_inverse]

    def g_back(self, v: np.ndarray | None) -> np.ndarray | None:
        """Constraint multipliers from stage order back to the original order (signs undone)."""
        return None if v is None else (self.g_sign * np.asarray(v).ravel())[self.g_inverse]


def _flat(v: Any) -> np.ndarray:
    return np.asarray(v.full() if isinstance(v, ca.DM) else v, dtype=np.float64).ravel()
