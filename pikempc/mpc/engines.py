"""The MPC controller's solve engines: an ``nlpsol`` (IPOPT, sqpmethod, fatrop) or the real-time iteration.

Both take the solver inputs of one control step (flat arrays in the transcription's order) and
return one :class:`~pikempc.control.solvers.SolverOutcome`; which engine a solver name gets is
the registry's answer (:func:`~pikempc.control.solvers.mpc_backend`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..base.casadi_bridge import BufferedFunction
from ..base.errors import ValidationError
from ..base.validation import as_int
from ..control.solvers import NLPBackend, RTIScheme, SolverOutcome, compiled_nlp_options, mpc_backend, qp_backend
from .codegen import COMPILE_FLAGS, RTI_INPUTS, compile_function, rti_step_function
from .rti import RealTimeIteration
from .stages import StageOrder
from .transcription import Transcription, column

__all__ = ["NLPEngine", "RTIEngine", "make_engine", "RTI_OPTIONS"]

#: The keys of ``solver_options`` with ``solver="rti"``.
RTI_OPTIONS = ("qpsol", "qpsol_options", "fallback", "fallback_options", "convexify_margin", "iterations", "hessian", "cold_iterations",
               "reuse_hessian")


class NLPEngine:
    """An ``nlpsol`` on the transcription's NLP (in stage order for a stage-wise plugin).

    The cold and warm instances are :attr:`Transcription.solver` and
    :attr:`Transcription.warm_solver` (read at each solve, so they can be replaced). With a
    ``compiler`` (a path) the nlpsol JIT-compiles its functions with it.
    """

    def __init__(
        self, backend: NLPBackend, transcription: Transcription, options: dict[str, Any], warm_options: dict[str, Any], compiler: str | None = None
    ) -> None:
        self.backend = backend
        self.transcription = tr = transcription
        self.order = StageOrder(tr) if backend.stagewise else None
        nlp = tr.nlp if self.order is None else self.order.nlp(tr.nlp)
        structure = {} if self.order is None else self.order.options()
        if compiler is not None:
            structure.update(compiled_nlp_options(compiler, COMPILE_FLAGS))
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

    A step with a previous solution's multipliers is ``iterations`` QPs (:class:`~pikempc.mpc.rti.RealTimeIteration`)
    from the shifted guess. A cold step (the first of a run, or after a failed step; with
    ``warm_start=False`` every step) is ``cold_iterations`` QPs from the cold guess and zero
    multipliers, or with ``cold_iterations=0`` a full solve of the fallback NLP backend; a step
    whose QP fails is a fallback solve too (then the outcome has ``fallback`` True and both statuses).

    With a ``compiler`` (a path) the warm step's QPs are one compiled function
    (:func:`~pikempc.mpc.codegen.rti_step_function`); the fallback runs uncompiled (on the MX NLP).
    """

    def __init__(
        self, scheme: RTIScheme, transcription: Transcription, options: dict[str, Any], warm_options: dict[str, Any], compiler: str | None = None
    ) -> None:
        unknown = sorted(set(options) - set(RTI_OPTIONS))
        if unknown:
            raise ValidationError(f"solver_options: with solver='rti' expected keys among {list(RTI_OPTIONS)}, got {unknown}")
        fallback = mpc_backend(str(options.get("fallback", scheme.fallback)))
        if not isinstance(fallback, NLPBackend):
            raise ValidationError(f"solver_options: 'fallback' must name an NLP solver, got {options['fallback']!r}")
        # compiled or not, the fallback is not: it runs at the first step of a run and after a failed QP
        self.fallback = NLPEngine(fallback, transcription, dict(options.get("fallback_options", {})), warm_options)
        qp = {"qpsol_options": dict(options.get("qpsol_options", {})), "convexify_margin": options.get("convexify_margin", scheme.convexify_margin),
              "hessian": str(options.get("hessian", scheme.hessian))}
        #: The later QPs of a step reuse its first QP's Hessian (compiled: of each call of ``iterations`` QPs).
        self.reuse_hessian = bool(options.get("reuse_hessian", scheme.reuse_hessian))
        qpsol = str(options.get("qpsol", scheme.qpsol))
        self.name = scheme.name
        self.iterations = as_int(options.get("iterations", scheme.iterations), "solver_options['iterations']", minimum=1)
        #: QP steps of a cold start from zero multipliers (0: the fallback's full solve).
        self.cold_iterations = as_int(options.get("cold_iterations", scheme.cold_iterations), "solver_options['cold_iterations']", minimum=0)
        self.n_g = transcription.n_g
        #: The compiled warm step (a :class:`~pikempc.base.casadi_bridge.BufferedFunction`; None uncompiled)
        #: and the seconds its compilation took.
        self.compiled, self.compile_time, self.closed_form_kernel = None, 0.0, False
        if compiler is None:
            self.iteration = RealTimeIteration(transcription, qp_backend(qpsol), qp_options=qp["qpsol_options"], convexify_margin=qp["convexify_margin"],
                                               hessian=qp["hessian"])
        else:
            step, sources = rti_step_function(transcription, iterations=self.iterations, qpsol=qpsol, reuse_hessian=self.reuse_hessian,
                                              compiler=compiler, **qp)
            compiled, self.compile_time = compile_function(step, compiler=compiler, link=qp_backend(qpsol).link, sources=sources)
            #: The kernel part of the QP data is closed-form C (:mod:`pikempc.mpc.kernel_stages`), not CasADi's derivatives.
            self.closed_form_kernel = bool(sources)
            self.compiled = BufferedFunction(compiled)

    def solve(self, *, lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None, **args: np.ndarray) -> SolverOutcome:
        """``iterations`` QP steps from ``x0`` when multipliers are given, else ``cold_iterations`` from
        zero multipliers (or, with none, and whenever a QP fails, the fallback's solve)."""
        cold = lam_g0 is None
        if cold and not self.cold_iterations:
            out = self.fallback.solve(**args)
            return replace(out, status=f"cold start, {self.fallback.backend.name}: {out.status}")
        n = self.cold_iterations if cold else self.iterations
        out = self._iterate(n, np.zeros(self.n_g) if cold else lam_g0, args)
        if out.success:
            return replace(out, status=f"cold start, {n} QPs: {out.status}" if cold else out.status)
        full = self.fallback.solve(**args) if cold else self.fallback.solve(lam_x0=lam_x0, lam_g0=lam_g0, **args)
        return replace(full, status=f"{self.name}: {out.status}; {self.fallback.backend.name}: {full.status}", fallback=True)

    def _iterate(self, n: int, lam: np.ndarray, args: dict[str, np.ndarray]) -> SolverOutcome:
        """``n`` QP steps from ``args["x0"]`` and ``lam`` (the compiled function's calls, of ``iterations`` QPs each, up to at least n)."""
        w, done = args["x0"], 0
        while done < n:
            if self.compiled is not None:
                out = self._compiled_step(**{**args, "x0": w, "lam_g0": lam})
            else:
                reuse = self.iteration.last_hessian if self.reuse_hessian and done % self.iterations else None
                out = self.iteration.step(w, lam, args["p"], args["lbx"], args["ubx"], args["lbg"], args["ubg"], hessian=reuse)
            if not out.success:
                return out
            done += out.iterations
            w, lam = out.x, out.lam_g
        return replace(out, iterations=done)

    def _compiled_step(self, **args: np.ndarray) -> SolverOutcome:
        """The compiled QPs (a failed QP raises there); not finite counts as failed."""
        try:
            x, lam_x, lam_g = self.compiled.all_outputs(*(args[k] for k in RTI_INPUTS))
        except RuntimeError as exc:
            return SolverOutcome(False, f"compiled QP failed: {str(exc).splitlines()[0]}", 0)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(lam_g))):
            return SolverOutcome(False, "compiled QP: step not finite", 0)
        return SolverOutcome(True, "compiled QPs: ok", self.iterations, x=x, lam_x=lam_x, lam_g=lam_g)


def make_engine(
    name: str, transcription: Transcription, options: dict[str, Any], warm_options: dict[str, Any] | None, warm_start: bool,
    compiler: str | None = None,
) -> NLPEngine | RTIEngine:
    """The engine of the MPC solver ``name`` (a ValidationError listing the choices for an unknown one).

    ``warm_options`` None: the (fallback) NLP backend's own warm-start options; none without ``warm_start``.
    ``compiler``: the C compiler's path for a compiled engine (on an MX transcription), or None.
    """
    backend = mpc_backend(name)
    if isinstance(backend, RTIScheme):
        fallback = mpc_backend(str(options.get("fallback", backend.fallback)))
        warm = getattr(fallback, "warm_start", {}) if warm_options is None else warm_options
        return RTIEngine(backend, transcription, options, dict(warm), compiler)
    warm = backend.warm_start if warm_options is None else warm_options
    return NLPEngine(backend, transcription, options, dict(warm) if warm_start else {}, compiler)
