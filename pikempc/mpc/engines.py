"""The MPC controller's solve engines: an ``nlpsol`` (IPOPT, sqpmethod, fatrop) or the real-time iteration.

Both take the solver inputs of one control step (flat arrays in the transcription's order) and
return one :class:`~pikempc.control.solvers.SolverOutcome`; which engine a solver name gets is
the registry's answer (:func:`~pikempc.control.solvers.mpc_backend`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..base.errors import ValidationError
from ..base.validation import as_int
from ..control.solvers import NLPBackend, RTIScheme, SolverOutcome, mpc_backend, qp_backend
from .rti import RealTimeIteration
from .stages import StageOrder
from .transcription import Transcription, column

__all__ = ["NLPEngine", "RTIEngine", "make_engine", "RTI_OPTIONS"]

#: The keys of ``solver_options`` with ``solver="rti"``.
RTI_OPTIONS = ("qpsol", "qpsol_options", "fallback", "fallback_options", "convexify_margin", "iterations")


class NLPEngine:
    """An ``nlpsol`` on the transcription's NLP (in stage order for a stage-wise plugin).

    The cold and warm instances are :attr:`Transcription.solver` and
    :attr:`Transcription.warm_solver` (read at each solve, so they can be replaced).
    """

    def __init__(self, backend: NLPBackend, transcription: Transcription, options: dict[str, Any], warm_options: dict[str, Any]) -> None:
        self.backend = backend
        self.transcription = tr = transcription
        self.order = StageOrder(tr) if backend.stagewise else None
        nlp = tr.nlp if self.order is None else self.order.nlp(tr.nlp)
        structure = {} if self.order is None else self.order.options()
        tr.solver = backend.build("mpc", nlp, backend.options("mpc", {**structure, **options}))
        tr.warm_solver = None
        if warm_options:
            tr.warm_solver = backend.build("mpc_warm", nlp, backend.options("mpc", {**structure, **warm_options, **options}))

    def solve(self, *, lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None, **args: np.ndarray) -> SolverOutcome:
        """One solve from ``x0`` with bounds and ``p``; the warm instance when multipliers are given."""
        tr = self.transcription
        duals = {} if lam_x0 is None else {"lam_x0": lam_x0, "lam_g0": lam_g0}
        solver = tr.warm_solver if duals and tr.warm_solver is not None else tr.solver
        args = {**args, **duals}
        if self.order is not None:
            args = self.order.to_stage(**args)
        out = self.backend.solve(solver, **{k: column(v) for k, v in args.items()})
        if self.order is None or out.x is None:
            return out
        o = self.order
        return replace(out, x=o.w_back(out.x), lam_x=o.w_back(out.lam_x), lam_g=o.g_back(out.lam_g))


class RTIEngine:
    """The real-time iteration with its fallback.

    A step with a previous solution's multipliers is ``iterations`` QPs (default 1: the RTI proper) (:class:`~pikempc.mpc.rti.RealTimeIteration`)
    from the shifted guess. A cold step (the first of a run, or after a failed step) is a full
    solve of the fallback NLP backend (so with ``warm_start=False`` every step is one), and so is
    a step whose QP fails (then the outcome has ``fallback`` True and both statuses).
    """

    def __init__(self, scheme: RTIScheme, transcription: Transcription, options: dict[str, Any], warm_options: dict[str, Any]) -> None:
        unknown = sorted(set(options) - set(RTI_OPTIONS))
        if unknown:
            raise ValidationError(f"solver_options: with solver='rti' expected keys among {list(RTI_OPTIONS)}, got {unknown}")
        fallback = mpc_backend(str(options.get("fallback", scheme.fallback)))
        if not isinstance(fallback, NLPBackend):
            raise ValidationError(f"solver_options: 'fallback' must name an NLP solver, got {options['fallback']!r}")
        self.fallback = NLPEngine(fallback, transcription, dict(options.get("fallback_options", {})), warm_options)
        self.iteration = RealTimeIteration(
            transcription, qp_backend(str(options.get("qpsol", scheme.qpsol))), qp_options=dict(options.get("qpsol_options", {})),
            convexify_margin=options.get("convexify_margin", scheme.convexify_margin),
        )
        self.name = scheme.name
        self.iterations = as_int(options.get("iterations", scheme.iterations), "solver_options['iterations']", minimum=1)

    def solve(self, *, lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None, **args: np.ndarray) -> SolverOutcome:
        """One QP step from ``x0`` when multipliers are given, else (or when the QP fails) the fallback's solve."""
        if lam_g0 is None:
            out = self.fallback.solve(**args)
            return replace(out, status=f"cold start, {self.fallback.backend.name}: {out.status}")
        a, w, lam = args, args["x0"], lam_g0
        for i in range(self.iterations):
            out = self.iteration.step(w, lam, a["p"], a["lbx"], a["ubx"], a["lbg"], a["ubg"])
            if not out.success:
                break
            w, lam = out.x, out.lam_g
        if out.success:
            return replace(out, iterations=self.iterations)
        full = self.fallback.solve(lam_x0=lam_x0, lam_g0=lam_g0, **args)
        return replace(full, status=f"{self.name}: {out.status}; {self.fallback.backend.name}: {full.status}", fallback=True)


def make_engine(
    name: str, transcription: Transcription, options: dict[str, Any], warm_options: dict[str, Any] | None, warm_start: bool
) -> NLPEngine | RTIEngine:
    """The engine of the MPC solver ``name`` (a ValidationError listing the choices for an unknown one).

    ``warm_options`` None: the (fallback) NLP backend's own warm-start options; none without ``warm_start``.
    """
    backend = mpc_backend(name)
    if isinstance(backend, RTIScheme):
        fallback = mpc_backend(str(options.get("fallback", backend.fallback)))
        warm = getattr(fallback, "warm_start", {}) if warm_options is None else warm_options
        return RTIEngine(backend, transcription, options, dict(warm))
    warm = backend.warm_start if warm_options is None else warm_options
    return NLPEngine(backend, transcription, options, dict(warm) if warm_start else {})
