"""The one registry of numerical solvers: per backend its options, its construction and its result.

Every other module asks this one: no solver name is compared and no ``stats()`` read elsewhere.

* **NLP backends** (:data:`NLP_SOLVERS`, CasADi ``nlpsol`` plugins): an :class:`NLPBackend` holds
  the quiet options (silent, ``error_on_fail: False``), the tuning per purpose (``"one_step"``:
  the one-step continuous-u controller started from a good action; ``"mpc"``: the receding-horizon
  NLP, re-solved one sampling time later anyway), the warm-start options (used only for solves
  from a previous primal-dual point) and the JIT options. :meth:`NLPBackend.build` constructs
  the ``nlpsol`` (a :class:`~pikempc.SolverError` on failure) and :meth:`NLPBackend.solve` calls
  it and reads the result into one :class:`SolverOutcome`.
* **MPC solvers** (:data:`MPC_SOLVERS`, :func:`mpc_backend`): the NLP backends, ``"fatrop"``
  (a stage-wise nlpsol, MPC only) and the real-time iteration ``"rti"`` (:class:`RTIScheme`: one
  QP per step on a **QP backend**, :data:`QP_SOLVERS`, CasADi ``conic`` plugins).
* **LP backends** (:data:`LP_BACKENDS`): classes of :class:`LinearProgram`, each built once for a
  size and then solved with new numbers, returning an :class:`LPOutcome`.

A new backend is one new entry in ``_NLP``, ``_MPC_NLP``, ``_QP`` or ``_LP``.

>>> backend = nlp_backend("ipopt")                                              # doctest: +SKIP
>>> solver = backend.build("demo", nlp, backend.options("mpc", {"ipopt.max_iter": 50}))  # doctest: +SKIP
>>> backend.solve(solver, x0=0.0, p=1.0).status                                # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import SolverError, ValidationError
from .protocol import INFEASIBLE, OPTIMAL, SOLVER_FAILED
from .solver_types import LinearProgram, LPOutcome, ScipyLP, SolverOutcome, flat, return_status

_Array = np.ndarray

__all__ = ["SolverOutcome", "NLPBackend", "NLP_SOLVERS", "WARM_START_IPOPT", "WARM_START_FATROP", "nlp_backend",
           "quiet_nlp_options", "compiled_nlp_options", "generated_nlp_backend", "QPBackend", "QP_SOLVERS", "qp_backend", "RTIScheme", "MPC_SOLVERS", "mpc_backend", "AUTO", "default_mpc_solver",
           "LPOutcome", "LinearProgram", "HighsLP", "ScipyLP", "LP_BACKENDS", "lp_backend"]


# ================================================================================== NLP backends
def _jit_options() -> dict[str, Any]:
    """CasADi JIT: compile the NLP's functions with the system C compiler (fresh dict per call)."""
    return {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}


def compiled_nlp_options(compiler: str, flags: tuple[str, ...]) -> dict[str, Any]:
    """``nlpsol`` options that JIT-compile all its functions with ``compiler`` (a path) and ``flags``;
    no ``expand`` (an MX NLP stays MX: its generated code stays small, see :mod:`pikempc.mpc.codegen`)."""
    return {"jit": True, "compiler": "shell", "expand": False,
            "jit_options": {"compiler": compiler, "flags": list(flags), "verbose": False}}


@dataclass(frozen=True, eq=False)
class NLPBackend:
    """One CasADi ``nlpsol`` plugin and everything pikempc knows about it.

    Parameters
    ----------
    name : str
        The registry name, also the CasADi plugin name.
    quiet : dict
        Options that silence the plugin (``error_on_fail: False`` is added by :meth:`options`).
    tuning : dict of str to dict
        Options per purpose (``"one_step"``, ``"mpc"``).
    warm_start : dict
        Options of solves that start from a previous primal-dual point (empty: none).
    stagewise : bool
        The plugin needs the NLP in stage order with the manual structure options
        (``structure_detection``, ``N``, ``nx``, ``nu``, ``ng``; :mod:`pikempc.mpc.stages`).
    codegen : bool
        CasADi can generate C code of the solver itself (sqpmethod; not IPOPT or fatrop, which
        call their own libraries), so that :meth:`pikempc.MPCController.generate_c` can write it.
    """

    name: str
    quiet: Mapping[str, Any]
    tuning: Mapping[str, Mapping[str, Any]]
    warm_start: Mapping[str, Any] = field(default_factory=dict)
    stagewise: bool = False
    codegen: bool = False

    def options(self, purpose: str | None = None, extra: Mapping[str, Any] | None = None, jit: bool = False) -> dict[str, Any]:
        """The ``nlpsol`` options: quiet, then JIT, then the tuning of ``purpose``, then ``extra``.

        Later entries override earlier ones (user options override tuning override quiet).

        Parameters
        ----------
        purpose : {"one_step", "mpc"} or None
            Whose tuning to apply; None: none.
        extra : dict, optional
            User options (e.g. ``{"ipopt.max_iter": 50}``), applied last.
        jit : bool
            Compile the NLP's functions with CasADi's JIT (needs a C compiler).
        """
        opts: dict[str, Any] = {**self.quiet, "error_on_fail": False}
        if jit:
            opts.update(_jit_options())
        if purpose is not None:
            if purpose not in self.tuning:
                raise ValidationError(f"purpose: expected one of {list(self.tuning)}, got {purpose!r}")
            opts.update(self.tuning[purpose])
        opts.update(extra or {})
        return opts

    def build(self, name: str, nlp: Mapping[str, Any], options: Mapping[str, Any]) -> ca.Function:
        """``casadi.nlpsol(name, plugin, nlp, options)``, or a :class:`~pikempc.SolverError`.

        Parameters
        ----------
        name : str
            Name of the CasADi Function.
        nlp : dict
            The NLP: ``{"x": ..., "p": ..., "f": ..., "g": ...}`` (CasADi expressions).
        options : dict
            Typically from :meth:`options`.
        """
        try:
            return ca.nlpsol(name, self.name, nlp, options)
        except RuntimeError as exc:
            raise SolverError(f"solver: cannot build CasADi nlpsol {self.name!r} with options {options}: {exc}") from None

    def solve(self, solver: Any, **inputs: Any) -> SolverOutcome:
        """Call ``solver(**inputs)`` (x0, lbx, ubx, lbg, ubg, p, lam_x0, lam_g0) and read its stats.

        A ``RuntimeError`` raised by the solver (e.g. a failing callback) becomes an outcome with
        ``success`` False, ``status`` ``"exception: <text>"`` and no arrays.
        """
        return call_solver(solver, inputs, iterations=0, multipliers="lam_g", objective="f")


def call_solver(solver: Any, inputs: dict[str, Any], *, iterations: int, multipliers: str, objective: str) -> SolverOutcome:
    """Call a CasADi nlpsol or conic ``solver(**inputs)`` and read its outcome.

    ``multipliers`` and ``objective`` name its outputs (``lam_g``/``f`` for an nlpsol,
    ``lam_a``/``cost`` for a conic); ``iterations`` is the count when the stats have none. A
    ``RuntimeError`` becomes an outcome with ``success`` False and ``status`` ``"exception: <text>"``.
    """
    try:
        sol = solver(**inputs)
        stats = solver.stats()
    except RuntimeError as exc:
        return SolverOutcome(False, f"exception: {exc}", 0)
    return SolverOutcome(
        success=bool(stats.get("success", False)),
        status=return_status(stats),
        iterations=int(stats.get("iter_count", iterations)),
        x=flat(sol.get("x")),
        lam_x=flat(sol.get("lam_x")),
        lam_g=flat(sol.get(multipliers)),
        f=flat(sol.get(objective)),
    )


#: IPOPT options of the warm solves (a previous solution's shifted multipliers available): start
#: from the shifted primal-dual point, keep it (almost) where it is, and start the barrier
#: parameter small. Never for cold solves (the first step of a run, the step after a fallback).
WARM_START_IPOPT: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-6,
}

_NLP: dict[str, NLPBackend] = {
    "ipopt": NLPBackend(
        "ipopt",
        quiet={"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False},
        tuning={
            # one-step problems from a good warm start: tight tolerance, few iterations, small initial barrier
            "one_step": {"ipopt.tol": 1e-8, "ipopt.max_iter": 100, "ipopt.mu_init": 1e-3},
            "mpc": {"ipopt.tol": 1e-6, "ipopt.max_iter": 200},
        },
        warm_start=WARM_START_IPOPT,
    ),
    "sqpmethod": NLPBackend(
        "sqpmethod",
        quiet={"qpsol": "qrqp", "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
               "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}},
        tuning={
            "one_step": {"max_iter": 50, "convexify_strategy": "regularize"},
            "mpc": {"max_iter": 100, "convexify_strategy": "eigen-clip"},
        },
        codegen=True,
    ),
}

#: Names of the NLP backends, in registry order.
NLP_SOLVERS: tuple[str, ...] = tuple(_NLP)


def nlp_backend(name: str) -> NLPBackend:
    """The NLP backend called ``name``, or a :class:`~pikempc.ValidationError` naming the choices."""
    if name not in NLP_SOLVERS:
        raise ValidationError(f"solver: expected one of {list(NLP_SOLVERS)}, got {name!r}")
    return _NLP[name]


def generated_nlp_backend() -> NLPBackend:
    """The NLP backend whose solver CasADi code-generates (sqpmethod): the full solves of generated C."""
    return next(b for b in _NLP.values() if b.codegen)


def quiet_nlp_options(solver: str, extra: Mapping[str, Any] | None = None, jit: bool = False) -> dict[str, Any]:
    """Options for ``casadi.nlpsol(..., solver, ...)``: silent, no exception on failure, then ``extra``.

    No tuning is applied; ``nlp_backend(solver).options(purpose, extra, jit)`` adds it.
    """
    return nlp_backend(solver).options(None, extra, jit=jit)


#: fatrop's options of the warm solves: a small initial barrier and bound push (fatrop has no
#: ``warm_start_init_point``; it starts from the given primal point and multipliers).
WARM_START_FATROP: dict[str, Any] = {"fatrop.mu_init": 1e-6, "fatrop.bound_push": 1e-9}

#: MPC-only NLP backends: fatrop needs the stage structure that only the MPC NLP has.
_MPC_NLP: dict[str, NLPBackend] = {
    "fatrop": NLPBackend(
        "fatrop",
        quiet={"fatrop.print_level": 0, "print_time": False},
        tuning={"mpc": {"fatrop.tol": 1e-6, "fatrop.max_iter": 200, "expand": True}},
        warm_start=WARM_START_FATROP,
        stagewise=True,
    ),
}


# ==================================================================================== QP backends
@dataclass(frozen=True, eq=False)
class QPBackend:
    """One CasADi ``conic`` plugin: its quiet options, its construction and its result.

    Parameters
    ----------
    name : str
        The registry name, also the CasADi plugin name.
    quiet : dict
        Options that silence the plugin (``error_on_fail: False`` is added by :meth:`options`).
    stagewise : bool
        The plugin needs the QP in stage order (HPIPM); see :class:`NLPBackend`.
    codegen : bool
        CasADi generates the plugin's C code (qrqp, daqp), so that a compiled real-time iteration can use it.
    link : tuple of str
        Compiler arguments its generated code needs (daqp: CasADi's bundled headers and static
        library); empty for self-contained code (qrqp), which :meth:`~pikempc.MPCController.generate_c` needs.
    """

    name: str
    quiet: Mapping[str, Any]
    stagewise: bool = False
    codegen: bool = False
    link: tuple[str, ...] = ()

    def options(self, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Quiet options, ``error_on_fail: False``, then ``extra``."""
        return {**self.quiet, "error_on_fail": False, **(extra or {})}

    def build(self, name: str, h: ca.Sparsity, a: ca.Sparsity, options: Mapping[str, Any]) -> ca.Function:
        """``casadi.conic`` for Hessian sparsity ``h`` and constraint-Jacobian sparsity ``a``, or a SolverError."""
        try:
            return ca.conic(name, self.name, {"h": h, "a": a}, options)
        except RuntimeError as exc:
            raise SolverError(f"solver: cannot build CasADi conic {self.name!r} with options {dict(options)}: {exc}") from None

    def solve(self, solver: Any, **inputs: Any) -> SolverOutcome:
        """Call ``solver(**inputs)`` (h, g, a, lba, uba, lbx, ubx, ...); ``lam_g`` is the QP's ``lam_a``."""
        return call_solver(solver, inputs, iterations=1, multipliers="lam_a", objective="cost")


_CASADI = os.path.dirname(ca.__file__)  # the wheel's bundled solver headers and libraries
_QP: dict[str, QPBackend] = {
    "qrqp": QPBackend("qrqp", {"print_iter": False, "print_header": False, "print_info": False}, codegen=True),
    "osqp": QPBackend("osqp", {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8}}),
    "hpipm": QPBackend("hpipm", {"hpipm": {"iter_max": 100}}, stagewise=True),
    "daqp": QPBackend("daqp", {}, codegen=True, link=(f"-I{_CASADI}/include", f"{_CASADI}/libdaqpstat.a")),
}

#: Names of the QP backends, in registry order.
QP_SOLVERS: tuple[str, ...] = tuple(_QP)


def qp_backend(name: str) -> QPBackend:
    """The QP backend called ``name``, or a :class:`~pikempc.ValidationError` naming the choices."""
    if name not in QP_SOLVERS:
        raise ValidationError(f"qpsol: expected one of {list(QP_SOLVERS)}, got {name!r}")
    return _QP[name]


# ============================================================================ real-time iteration
@dataclass(frozen=True, eq=False)
class RTIScheme:
    """The real-time iteration: one SQP step (one QP) per control step, and its defaults.

    Parameters
    ----------
    name : str
    qpsol : str
        Default QP backend (:data:`QP_SOLVERS`).
    fallback : str
        Default NLP backend of the cold starts and of the steps whose QP fails.
    convexify_margin : float
        Smallest eigenvalue of each block of the QP Hessian (eigenvalue clipping).
    iterations : int
        SQP steps per control step (1: the real-time iteration proper; the default 3 is the
        fewest that keep the closed-loop tracking error clearly within 5 % of IPOPT's, see
        :class:`~pikempc.MPCController`).
    hessian : str
        The QP Hessian (:data:`pikempc.mpc.rti.HESSIANS`).
    cold_iterations : int
        QP steps of a cold start (no previous solution) from zero multipliers; 0: a full solve of
        the fallback NLP backend.
    reuse_hessian : bool
        The later QPs of a step (of each ``iterations`` QPs) reuse its first QP's Hessian (off by
        default: measured, PIKE then tracked worse than its prior, see :class:`~pikempc.MPCController`).
    """

    name: str = "rti"
    qpsol: str = "daqp"
    fallback: str = "ipopt"
    convexify_margin: float = 1e-7
    iterations: int = 3
    hessian: str = "exact"
    cold_iterations: int = 6
    reuse_hessian: bool = False


_RTI = RTIScheme()

#: Names the MPC controller accepts: the NLP backends, fatrop and the real-time iteration.
MPC_SOLVERS: tuple[str, ...] = NLP_SOLVERS + tuple(_MPC_NLP) + (_RTI.name,)


#: The MPC controller's default solver name: resolved by :func:`default_mpc_solver`.
AUTO = "auto"


def default_mpc_solver(nonlinear_inequalities: bool) -> str:
    """``"auto"`` resolved: IPOPT when the problem has nonlinear inequality rows (state or chance
    constraints, hard or exact-penalty: a fixed number of SQP steps does not make them hold; on
    the cart-pole RTI let the cart pass the limit by 1.3 mm where IPOPT's passed it by 0.4 mm; see
    :class:`~pikempc.mpc.MPCController`), else the RTI."""
    return _NLP["ipopt"].name if nonlinear_inequalities else _RTI.name


def mpc_backend(name: str) -> NLPBackend | RTIScheme:
    """The MPC solver called ``name`` (an NLPBackend or the RTIScheme), or a ValidationError naming the choices."""
    if name in NLP_SOLVERS:
        return _NLP[name]
    if name in _MPC_NLP:
        return _MPC_NLP[name]
    if name == _RTI.name:
        return _RTI
    raise ValidationError(f"solver: expected one of {[AUTO, *MPC_SOLVERS]}, got {name!r}")


# =================================================================================== LP backends
class HighsLP(LinearProgram):
    """CasADi's ``highs`` conic plugin, built once (silent, ``error_on_fail: False``)."""

    name = "highs"

    def __init__(self, n_x: int, n_eq: int, n_ub: int, label: str = "lp") -> None:
        super().__init__(n_x, n_eq, n_ub)
        if not ca.has_conic(self.name):
            raise SolverError(f"backend: CasADi has no {self.name!r} conic plugin here; use backend='scipy'")
        opts: dict = {"error_on_fail": False, "highs": {"output_flag": False}}
        structure = {"h": ca.Sparsity(self.n_x, self.n_x), "a": ca.Sparsity.dense(self.n_eq + self.n_ub, self.n_x)}
        self._solver = ca.conic(label, self.name, structure, opts)

    def solve(self, c: _Array, A_eq: _Array, b_eq: _Array, A_ub: _Array, b_ub: _Array, ub: _Array | None = None) -> LPOutcome:
        A = np.vstack([A_eq, A_ub])
        lba = np.concatenate([b_eq, np.full(self.n_ub, -np.inf)])
        uba = np.concatenate([b_eq, b_ub])
        try:
            sol = self._solver(g=c, a=A, lba=lba, uba=uba, lbx=0.0, ubx=np.inf if ub is None else ub)
        except RuntimeError as exc:  # the plugin itself raised
            return LPOutcome(SOLVER_FAILED, None, str(exc))
        stats = self._solver.stats()
        message = str(stats.get("return_status", ""))
        if not stats.get("success", False):
            return LPOutcome(INFEASIBLE if "infeasible" in message.lower() else SOLVER_FAILED, None, message)
        return LPOutcome(OPTIMAL, np.asarray(sol["x"]).ravel(), message)


_LP: dict[str, type[LinearProgram]] = {"highs": HighsLP, "scipy": ScipyLP}

#: Names of the LP backends, in registry order.
LP_BACKENDS: tuple[str, ...] = tuple(_LP)


def lp_backend(name: str) -> type[LinearProgram]:
    """The LP backend (a :class:`LinearProgram` class) called ``name``, or a ValidationError."""
    if name not in LP_BACKENDS:
        raise ValidationError(f"backend: expected one of {list(LP_BACKENDS)}, got {name!r}")
    return _LP[name]
