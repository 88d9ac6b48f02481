"""The receding-horizon MPC controller: one NLP built once, warm-started by shifting the last plan."""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np

from ..base.errors import NonFiniteError, ValidationError
from ..base.validation import as_point, check_kwargs_empty
from ..control.protocol import INFEASIBLE, OPTIMAL, SOLVER_FAILED, ControllerBase, ControlStep
from ..control.solvers import AUTO, WARM_START_IPOPT, SolverOutcome, default_mpc_solver
from .action_starts import ActionStarts
from .codegen import resolve_compiler, step_arguments, write_c
from .engines import make_engine
from ..embedding.estimator import KernelEmbedding
from .problem import MPCProblem
from .result import MPCStepInfo
from .transcription import Transcription

__all__ = ["MPCController", "WARM_START_IPOPT"]

#: What ``MPCController._build`` makes from the problem (not pickled: rebuilt on unpickling).
_BUILT = frozenset({"transcription", "_engine", "embedded_cost", "_indicators", "_embedded_indicators", "_built_version", "build_time"})


class MPCController(ControllerBase):
    """Solve an :class:`MPCProblem` at every step and apply the first input.

    Implements the controller protocol of :mod:`pikempc.control` (``reference_horizon = H``:
    the closed-loop simulator passes the next H reference rows), so it runs in
    :func:`pikempc.simulate.simulate`.

    Parameters
    ----------
    problem : MPCProblem
    solver : {"auto", "rti", "ipopt", "sqpmethod", "fatrop"}, default "auto"
        ``"auto"``: ``"rti"`` (also with an ``input_rate``: on the unicycle below with
        ``|du| <= (1, 15)``, 6 runs, compiled RTI tracked at E = 0.2829 against IPOPT's 0.2830 in
        0.95 against 7.5 ms, with no failed QP on daqp and 18 IPOPT fallbacks in 360 steps on
        qrqp), or ``"ipopt"`` when the problem has state or chance constraints
        (nonlinear inequalities, which a fixed number of SQP steps does not make hold: measured,
        RTI violates hard state constraints and chance constraints that IPOPT keeps). With the
        default exact-penalty ones on ``examples/cartpole_mpc.py`` (5 seeds, H = 10, ``|p| <= 0.5``,
        the two runs side by side on 2 cores) compiled RTI stabilised as IPOPT did (PIKE E = 3.930
        against 3.931, no failure, no pole fell) in median steps of 2.0-4.5 against 3.6-7.1 ms, but
        let PIKE's cart pass the limit by up to 1.3 mm against 0.4 (an earlier, uncompiled RTI on
        qrqp stabilised up to 30 % worse); fatrop (an earlier run) gave IPOPT's closed loops.
        ``"rti"``: the real-time iteration (:mod:`pikempc.mpc.rti`): from the shifted previous
        solution and multipliers, ``iterations`` SQP steps (default 3), each one QP (default
        ``daqp``; ``"qrqp"``, ``"hpipm"`` and ``"osqp"`` too) of the NLP's convexified Hessian
        (``hessian``: the Lagrangian's, default, or ``"gauss-newton"``; with ``reuse_hessian``
        the step's first QP's for all of them) and linearised constraints. A **cold
        start** (the first step of a run, every step with ``warm_start=False``) is
        ``cold_iterations`` QPs (default 6) from the cold guess and zero multipliers.
        **Fallback:** a step whose QP fails (and a cold start with ``cold_iterations=0``) is a
        full solve of the ``fallback`` NLP backend (default IPOPT, warm-started where it can be;
        the step's ``details["solver_fallback"]`` says so); if that fails too, the failure rule below.
        ``"ipopt"``, ``"sqpmethod"``: a full ``nlpsol`` solve per step. ``"fatrop"``: the
        structure-exploiting interior point on the NLP in stage order (:mod:`pikempc.mpc.stages`;
        not with ``input_rate``, whose rows couple stages).

        **The default** is the fastest configuration whose closed-loop tracking error stays
        within 5 % of IPOPT's, whose SQP iterations converge and with which PIKE beats its prior
        on the grid, measured by ``examples/benchmark_mpc.py`` (unicycle, PIKE at M = 500 with its
        length scale and lambda by leave-one-out, H = 10, 10 runs of 60 steps, the same seeds for
        every solver, in one process; error = the ratio of the mean tracking errors to IPOPT's,
        over the whole run and after its first 5 steps). Median / p99 step, error ratios: IPOPT
        7.7 / 26 ms, 1, 1 (E = 0.2754); **RTI compiled (the default with a C compiler) 0.97 / 5.5
        ms, 1.000, 1.000: 7.9x faster than IPOPT**; uncompiled 5.4 / 15 ms, 1.000, 1.000. The
        default controller on the prior alone gives E = 0.297, on the oracle 0.2755. Compiled
        variants: two QPs 0.69 ms, 1.001, 1.007; one QP 0.43 ms, 1.02, 1.21; the Hessian reused
        (``reuse_hessian=True``) 0.84 ms, 1.000; Gauss-Newton (two QPs, ``convexify_margin=1e-3``)
        0.57 ms, 1.05, 1.48, its iterations do not converge (:data:`pikempc.mpc.rti.HESSIANS`);
        qrqp 0.98 / 6.2 ms, 1.000; IPOPT cold starts (``cold_iterations=0``) p99 25 ms; HPIPM 16 ms
        with 30 failed QPs. sqpmethod failed on 390 of 600 steps. Fewer QPs than three lost to the
        prior elsewhere: :doc:`/user_guide/control` has the grid and the embedding with lambda alone
        by leave-one-out, on which two QPs and one tracked worse than the prior.
    solver_options : dict, optional
        Merged into the ``nlpsol`` options, e.g. ``{"ipopt.max_iter": 50}``. With ``"rti"``: the
        keys ``iterations``, ``cold_iterations``, ``hessian``, ``reuse_hessian``, ``qpsol``,
        ``qpsol_options``, ``fallback``, ``fallback_options`` and ``convexify_margin`` (:data:`pikempc.mpc.engines.RTI_OPTIONS`).
    warm_start : bool, default True
        Start each solve from the previous plan shifted by one step (its last input repeated,
        its last state extended by the mean prediction) and from its shifted multipliers.
        False: every solve starts from the cold guess.
    u_init : array_like of shape (n_inputs,), optional
        The input of the cold guess (repeated over the horizon, with the mean rollout as the
        state guess); default the centre of the input box (0 where unbounded).
    actions : ActionSet or array_like of shape (P, n_inputs), optional
        Candidate first inputs (the first-step cost is nonconvex in u). On a cold guess the
        action of lowest first-step expected cost (computed like the action-set controller,
        O(M P)) becomes the first input of the guess, and the state guess is re-rolled from
        ``x``. With H = 1 (where the first-step cost is the whole objective) it also replaces a
        warm guess whose first input it beats. With H = 1 and ``warm_start=False`` this is the
        start of :class:`~pikempc.control.ContinuousController`.
    warm_solver_options : dict, optional
        Solver options of the warm solves only (those with a previous solution's multipliers);
        default the backend's warm-start options of :mod:`pikempc.control.solvers`
        (:data:`WARM_START_IPOPT` with IPOPT and as RTI's fallback, none with sqpmethod). ``solver_options``
        take precedence. ``{}``: warm solves use the same options as cold ones (then only the
        shifted start differs).
    compile : bool or "auto", default "auto"
        True: compile the NLP (on MX, as every controller builds it; the embedding's data are
        parameters) with the system C compiler (:mod:`pikempc.mpc.codegen`; ``$PIKEMPC_CC``, else
        ``gcc`` or ``cc``; a :class:`~pikempc.SolverError` without one): ``"rti"``'s warm step
        becomes one compiled function of its QPs (on daqp or qrqp; its IPOPT fallback runs
        uncompiled), the nlpsol solvers JIT-compile their functions. ``"auto"``: compile the
        real-time iteration when a compiler is found (else warn and run uncompiled), leave the
        nlpsol solvers uncompiled (their JIT is not cached: measured, builds of 28 s for IPOPT and
        97 s for fatrop against 0.1 and 5.8 s, for steps 1.1x and 3.2x faster); ``$PIKEMPC_COMPILE=0``
        makes ``"auto"`` uncompiled. Compiling takes 2-4 s, once per process for each problem
        structure (horizon, costs, options, data capacity: the compiled code is cached by its
        source), and an embedding update does not recompile unless the data outgrow the NLP's
        capacity (:mod:`pikempc.embedding.data_parameters`). Measured by ``benchmark_mpc.py``
        (M = 500, H = 10, see ``solver``): median step uncompiled / compiled, RTI 5.4 / 0.97 ms
        (compiled, the Gaussian-kernel part of its QP data is closed-form C:
        :mod:`pikempc.mpc.kernel_stages`), IPOPT 7.7 / 7.0, fatrop 90 / 29.

    Notes
    -----
    **Solver failure.** When the solver does not report success (or raises), the step's status is
    ``"infeasible"`` when the solver says so (e.g. IPOPT's ``Infeasible_Problem_Detected``: a
    ``hard=True`` state constraint or a hard chance constraint no plan meets), else
    ``"solver_failed"`` (the solver's own status in ``solver_status``); ``fallback`` is True
    and the input applied is the previous plan shifted by one step, i.e. the previous plan's
    second input, which satisfies the input box and rate limits; its states are re-predicted from
    the measured state. The shifted plan becomes the current plan, so consecutive failures walk
    along it (its last input repeated past its end). With no previous plan (first step of a run)
    the fallback is ``u_init`` repeated. The slacks of the fallback plan are recomputed for it,
    ``max(h(x_k), 0)`` per soft row (``max(p_k - delta, 0)`` for a soft chance row), so ``cost``
    and ``max_slack`` describe the plan actually used. The same fallback applies when the
    first-step weights cannot be computed (the stage cost is not finite on the embedding's samples,
    a :class:`~pikempc.NonFiniteError`): no solve, ``solver_status`` ``"weights: ..."`` and
    ``cost`` ``inf`` (the plan's embedded first-step cost is undefined).

    **Constraint violation.** ``details["state_violation"]`` is the returned plan's largest
    state-constraint violation ``max(h(x_k), 0)`` over its predicted states x_1..x_H (hard and
    exact-penalty rows alike; 0 without state constraints); over a run,
    :attr:`~pikempc.simulate.SimulationResult.state_violation`.
    """

    def __init__(
        self,
        problem: MPCProblem,
        *,
        solver: str = AUTO,
        solver_options: dict[str, Any] | None = None,
        warm_start: bool = True,
        u_init: Any = None,
        actions: Any = None,
        warm_solver_options: dict[str, Any] | None = None,
        compile: bool | str = "auto",
        **kwargs: Any,
    ) -> None:
        check_kwargs_empty(kwargs, "MPCController()")
        if not isinstance(problem, MPCProblem):
            raise TypeError(f"problem: expected an MPCProblem, got {type(problem).__name__}")
        self.problem = problem
        self.n_states, self.n_inputs, self.n_reference = problem.n_states, problem.n_inputs, problem.n_reference
        self.horizon = self.reference_horizon = problem.horizon
        self.warm_start = bool(warm_start)
        nonlinear = bool(problem.state_constraints or problem.chance_constraints)
        #: The solver name in use (``"auto"`` resolved).
        self.solver = default_mpc_solver(nonlinear) if solver == AUTO else str(solver)
        self._solver_options, self._warm_solver_options = dict(solver_options or {}), warm_solver_options
        self._actions = None if actions is None else ActionStarts(problem, actions)
        #: The C compiler's path when compiled, else None ("auto" compiles the real-time iteration only:
        #: its compiled step is cached per structure, an nlpsol's JIT is not and gains less).
        self.compiler = resolve_compiler(False if compile == "auto" and self.solver != "rti" else compile)
        #: How many times the NLP was built: once, and again only after an embedding update whose
        #: data do not fit its parameters (:mod:`pikempc.embedding.data_parameters`).
        self.n_builds = 0
        self._build()
        box = problem.input_box
        if u_init is None:
            u = np.zeros(self.n_inputs)
            if box is not None:  # the box's centre where it is bounded, 0 (clipped) where not
                bounded = np.isfinite(box.low) & np.isfinite(box.high)
                u[bounded] = 0.5 * (box.low[bounded] + box.high[bounded])
                u = np.clip(u, box.low, box.high)
        else:
            u = as_point(u_init, "u_init", self.n_inputs)
            if box is not None and not bool(box.contains(u)[0]):
                raise ValidationError(f"u_init: expected an input inside {box!r}, got {u.tolist()}")
        self.u_init = u
        self.reset()

    def _build(self, grow: bool = False) -> None:
        """The transcription and the solver's engine on the model's current data (again after an
        embedding update that its data parameters cannot take, with grown capacities)."""
        start = time.perf_counter()
        problem = self.problem
        self.transcription = tr = Transcription(problem, symbolic="MX", grow_from=self.transcription.data if grow else None)
        # the solver's engine: for an nlpsol two instances on one NLP graph (cold solves, and with
        # warm-start options solves from a previous primal-dual point), for "rti" its QP and its
        # fallback nlpsol; the user's options take precedence
        self._engine = make_engine(self.solver, tr, self._solver_options, self._warm_solver_options, self.warm_start, self.compiler)
        #: The first-step embedded cost of the state part l(y, 0, r) (the embedding's EmbeddedCost), or None.
        self.embedded_cost = tr.first_step
        #: Per chance constraint, its exact indicator (a Cost) and that indicator embedded (None for a model).
        self._indicators = [c.indicator_cost(d) for c, d in zip(problem.chance_constraints, tr.chance_distance)]
        self._embedded_indicators = [problem.prediction.embed(ind) for ind in self._indicators]
        if self._actions is not None:
            self._actions.transcription = tr
        embedding = self.embedding
        self._built_version = None if embedding is None else embedding.data_version_
        self.n_builds += 1
        self.build_time = time.perf_counter() - start

    def __getstate__(self) -> dict[str, Any]:
        # The built NLP is hundreds of MB of serialised CasADi Functions (slower to deserialise than
        # to build): a copy keeps the problem, the options and the warm start, and rebuilds the rest.
        state = {k: v for k, v in vars(self).items() if k not in _BUILT}
        if self._actions is not None:
            state["_actions"] = copy.copy(self._actions)
            state["_actions"].transcription = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        vars(self).update(state)
        self._build()

    def __repr__(self) -> str:
        return f"MPCController({self.problem!r}, solver={self.solver!r}, warm_start={self.warm_start}, compile={self.compiler is not None})"

    def reset(self) -> None:
        """Forget the previous plan and input (before a new closed-loop run)."""
        super().reset()
        self._plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._u_prev: np.ndarray | None = None
        self._duals: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def embedding(self) -> KernelEmbedding | None:
        """The problem's prediction model if it is a :class:`~pikempc.KernelEmbedding`, else None."""
        model = self.problem.model
        return model if isinstance(model, KernelEmbedding) else None

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The current plan (inputs (H, n_inputs), states x_1..x_H (H, n_states)), or None."""
        return None if self._plan is None else (self._plan[0].copy(), self._plan[1].copy())

    def step(self, x: Any, t: int = 0, reference: Any = None) -> ControlStep:
        """The first input of the H-step plan for state ``x`` at step ``t``.

        Parameters
        ----------
        x : array_like of shape (n_states,)
        t : int
            Step index; selects the rows of the problem's stored reference.
        reference : array_like of shape (H, n_reference), optional
            The next H reference rows (row k targets the state after input k). Default: the
            problem's stored reference from row ``t``.

        Returns
        -------
        ControlStep
            ``u`` (n_inputs,) and an :class:`MPCStepInfo`.
        """
        window = self.problem.reference_window(int(t), reference)
        return super().step(x, t, window if self.n_reference else None)

    def generate_c(self, directory: Any, *, name: str = "mpc_step") -> dict[str, Any]:
        """Write self-contained C source and header of one MPC step (:mod:`pikempc.mpc.codegen`).

        The problem's constants (the embedding's samples and coefficients, bounds, costs) are
        baked in. ``solver="rti"``: ``name`` is the warm step (its QPs on qrqp from the given
        guess and multipliers) and ``name_solve`` a full sqpmethod solve for cold starts;
        ``"sqpmethod"``: ``name`` is the full solve. Other solvers (IPOPT, fatrop) cannot be
        generated: a :class:`~pikempc.ValidationError`. Inputs ``(x, reference, weights, u_prev,
        has_prev, w0, lam_x0, lam_g0)`` and outputs ``(u, w, lam_x, lam_g, cost)``, documented in
        the header; :meth:`c_step_inputs` gives the inputs of the controller's next step.

        Parameters
        ----------
        directory : str or Path
            Created if missing; receives ``name.c`` and ``name.h``.
        name : str
            The C function's name (a C identifier).

        Returns
        -------
        dict
            ``{"source": Path, "header": Path}``.
        """
        return write_c(self, directory, name)

    def c_step_inputs(self, x: Any, t: int = 0, reference: Any = None) -> dict[str, np.ndarray]:
        """The inputs of the generated step (:meth:`generate_c`) that the next :meth:`step` uses.

        Parameters
        ----------
        x, t, reference
            As in :meth:`step`.

        Returns
        -------
        dict of str to ndarray
            ``x``, ``reference``, ``weights``, ``u_prev``, ``has_prev`` and the warm start
            ``w0``, ``lam_x0``, ``lam_g0`` (zeros without a previous solution), flat.
        """
        return step_arguments(self, x, t, reference)

    # ------------------------------------------------------------------ internals
    def _follow_update(self) -> None:
        """After an embedding update: its data into the NLP's parameters, or a rebuild when they do not fit."""
        if self.transcription.refresh():
            self._built_version = self.embedding.data_version_
        else:
            self._build(grow=True)

    def _guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tr = self.transcription
        n_s = tr.slack_index.stop - tr.slack_index.start
        if self.warm_start and self._plan is not None:
            return self._shifted(self._plan)
        U = np.tile(self.u_init, (self.horizon, 1))
        return U, self.problem.prediction.rollout(x0, U)[1:], np.zeros(n_s)

    def _shifted(self, plan: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan moved one step earlier (inputs, states and slacks alike, as the multipliers);
        the new last state is the mean prediction from the old last state and input."""
        U, X, s = plan
        tr = self.transcription
        U_new, X_new, s_new = tr.unpack(tr.shift_primal(tr.pack(U, X, s)))
        X_new = X_new.copy()
        X_new[-1] = tr.next_state(X[-1], U[-1])
        return U_new.copy(), X_new, s_new.copy()

    def _step(self, x: np.ndarray, t: int, reference: np.ndarray) -> ControlStep:
        start = time.perf_counter()
        if self._built_version is not None and self._built_version != self.embedding.data_version_:
            self._follow_update()
        tr = self.transcription
        ref = reference.reshape(self.horizon, self.n_reference)
        failure = None
        try:
            weights = None if self.embedded_cost is None else self.embedded_cost.weights_at(ref[0])
        except NonFiniteError as exc:  # the stage cost is not finite on the samples: no first-step cost
            weights, failure = np.zeros(tr.n_weights), f"weights: {exc}"
        p = tr.step_parameters(x, ref, weights, self._u_prev)
        sol, success, solver_status, iterations, solver_fallback = None, False, failure or "", 0, False
        if failure is None:
            sol = self._solve(x, ref, weights, p)
            success, solver_status, iterations, solver_fallback = sol.success, sol.status, sol.iterations, sol.fallback
        if success and sol is not None and sol.x is not None:
            w = sol.x
            U, X, S = tr.unpack(w)
            U = self._feasible_inputs(U)
            status, fallback = OPTIMAL, False
            if self.warm_start:
                self._duals = tr.shift_duals(sol.lam_x, sol.lam_g)
        else:
            U = self._shifted(self._plan)[0] if self._plan is not None else np.tile(self.u_init, (self.horizon, 1))
            X = self.problem.prediction.rollout(x, U)[1:]  # the fallback plan predicted from the measured state
            S = tr.slacks(U, X, p)  # and the slacks of that plan (not the solver's or the old plan's)
            status, fallback = (INFEASIBLE if "infeasib" in solver_status.lower() else SOLVER_FAILED), True
            self._duals = None
        w = tr.pack(U, X, S)
        self._plan = (U, X, S)
        u = U[0].copy()
        self._u_prev = u
        cost = tr.cost(w, p) if failure is None else float("inf")
        smoothed = tr.first_step_probabilities(w, p)
        exact = np.array([self._exact_probability(i, x, u) for i in range(len(self._indicators))])
        info = MPCStepInfo(
            status=status,
            cost=cost,
            solve_time=time.perf_counter() - start,
            fallback=fallback,
            details={
                "iterations": iterations, "solver_status": solver_status, "solver_fallback": solver_fallback,
                "state_violation": tr.state_violation(w, p),
            },
            predicted_states=np.vstack([x[None, :], X]),
            predicted_inputs=U.copy(),
            iterations=iterations,
            solver_status=solver_status,
            embedded_probability=exact,
            smoothed_probability=smoothed,
            max_slack=float(np.max(S, initial=0.0)),
        )
        return ControlStep(u, info)

    def _solve(self, x: np.ndarray, ref: np.ndarray, weights: np.ndarray | None, p: np.ndarray) -> SolverOutcome:
        """One NLP solve from the (warm or cold) guess, read by the solver registry."""
        tr = self.transcription
        U0, X0, S0 = self._guess(x)
        if self._actions is not None:
            U0, X0 = self._actions.improve(x, ref, weights, U0, X0, S0, p, cold=self._plan is None or not self.warm_start)
        lbg, ubg = tr.lbg, tr.ubg
        if tr.rate_first_index is not None:
            lbg, ubg = lbg.copy(), ubg.copy()
            if self._u_prev is not None:
                lbg[tr.rate_first_index] = self._u_prev - self.problem.input_rate
                ubg[tr.rate_first_index] = self._u_prev + self.problem.input_rate
        # the warm-start options (and RTI's single QP) only where there is a previous primal-dual point
        duals = {} if self._duals is None else {"lam_x0": self._duals[0], "lam_g0": self._duals[1]}
        return self._engine.solve(x0=tr.pack(U0, X0, S0), lbx=tr.lbw, ubx=tr.ubw, lbg=lbg, ubg=ubg, p=p, **duals)

    def _feasible_inputs(self, U: np.ndarray) -> np.ndarray:
        """Remove the solver's rounding outside the box and the first-step rate limit."""
        box = self.problem.input_box
        if box is not None:
            U = np.clip(U, box.low, box.high)
        if self.problem.input_rate is not None and self._u_prev is not None:
            U = U.copy()
            U[0] = np.clip(U[0], self._u_prev - self.problem.input_rate, self._u_prev + self.problem.input_rate)
        return U

    def _exact_probability(self, i: int, x: np.ndarray, u: np.ndarray) -> float:
        embedded = self._embedded_indicators[i]
        if embedded is None:
            y = self.problem.prediction.next_state(x, u)[None, :]
            return float(self._indicators[i].values(y, np.zeros(0))[0])
        return float(embedded(x[None, :], u[None, :])[0])
