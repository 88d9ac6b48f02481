"""The receding-horizon MPC controller: one NLP built once, warm-started by shifting the last plan."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..base.errors import NonFiniteError, ValidationError
from ..base.validation import as_point, check_kwargs_empty
from ..control.action_values import make_action_values
from ..control.seeding import ActionSeeder
from ..control.protocol import OPTIMAL, SOLVER_FAILED, ControllerBase, ControlStep
from ..control.solvers import WARM_START_IPOPT, SolverOutcome, nlp_backend
from ..embedding.estimator import KernelEmbedding
from .problem import MPCProblem
from .result import MPCStepInfo
from .transcription import Transcription, column

__all__ = ["MPCController", "WARM_START_IPOPT"]


class MPCController(ControllerBase):
    """Solve an :class:`MPCProblem` at every step and apply the first input.

    Implements the controller protocol of :mod:`pikempc.control` (``reference_horizon = H``:
    the closed-loop simulator passes the next H reference rows), so it runs in
    :func:`pikempc.simulate.simulate`.

    Parameters
    ----------
    problem : MPCProblem
    solver : {"ipopt", "sqpmethod"}
    solver_options : dict, optional
        Merged into the ``nlpsol`` options, e.g. ``{"ipopt.max_iter": 50}``.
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
        (:data:`WARM_START_IPOPT` with IPOPT, none with sqpmethod). ``solver_options``
        take precedence. ``{}``: warm solves use the same options as cold ones (then only the
        shifted start differs).

    Notes
    -----
    **Solver failure.** When the solver does not report success (or raises), the step's status is
    ``"solver_failed"`` (the solver's own status in ``solver_status``), ``fallback`` is True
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
    """

    def __init__(
        self,
        problem: MPCProblem,
        *,
        solver: str = "ipopt",
        solver_options: dict[str, Any] | None = None,
        warm_start: bool = True,
        u_init: Any = None,
        actions: Any = None,
        warm_solver_options: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        check_kwargs_empty(kwargs, "MPCController()")
        if not isinstance(problem, MPCProblem):
            raise TypeError(f"problem: expected an MPCProblem, got {type(problem).__name__}")
        self.problem = problem
        self.n_states, self.n_inputs, self.n_reference = problem.n_states, problem.n_inputs, problem.n_reference
        self.horizon = self.reference_horizon = problem.horizon
        self.warm_start = bool(warm_start)
        start = time.perf_counter()
        self._backend = backend = nlp_backend(solver)
        if warm_solver_options is None:
            warm_solver_options = backend.warm_start
        warm_options = dict(warm_solver_options) if self.warm_start else {}
        options = dict(solver_options or {})
        self.transcription = tr = Transcription(problem)
        # two nlpsol instances on one NLP graph, both built once: cold solves, and (with warm-start
        # options) solves from a previous primal-dual point; the user's options take precedence
        tr.solver = backend.build("mpc", tr.nlp, backend.options("mpc", options))
        if warm_options:
            tr.warm_solver = backend.build("mpc_warm", tr.nlp, backend.options("mpc", {**warm_options, **options}))
        pred = problem.prediction
        #: The first-step embedded cost of the state part l(y, 0, r) (the embedding's EmbeddedCost), or None.
        self.embedded_cost = self.transcription.first_step
        #: Per chance constraint, its exact indicator (a Cost) and that indicator embedded (None for a model).
        self._indicators = [c.indicator_cost(d) for c, d in zip(problem.chance_constraints, self.transcription.chance_distance)]
        self._embedded_indicators = [pred.embed(ind) for ind in self._indicators]
        self.build_time = time.perf_counter() - start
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
        self._actions = None if actions is None else _ActionStarts(problem, actions)
        if self._actions is not None:
            self._actions.transcription = self.transcription
        self.reset()

    def __repr__(self) -> str:
        return f"MPCController({self.problem!r}, solver={self._backend.name!r}, warm_start={self.warm_start})"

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

    # ------------------------------------------------------------------ internals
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
        X_new[-1] = self.problem.prediction.next_state(X[-1], U[-1])
        return U_new.copy(), X_new, s_new.copy()

    def _step(self, x: np.ndarray, t: int, reference: np.ndarray) -> ControlStep:
        start = time.perf_counter()
        tr = self.transcription
        ref = reference.reshape(self.horizon, self.n_reference)
        failure = None
        try:
            weights = None if self.embedded_cost is None else self.embedded_cost.weights_at(ref[0])
        except NonFiniteError as exc:  # the stage cost is not finite on the samples: no first-step cost
            weights, failure = np.zeros(tr.n_weights), f"weights: {exc}"
        p = tr.parameters(x, ref, weights)
        sol, success, solver_status, iterations = None, False, failure or "", 0
        if failure is None:
            sol = self._solve(x, ref, weights, p)
            success, solver_status, iterations = sol.success, sol.status, sol.iterations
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
            status, fallback = SOLVER_FAILED, True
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
            details={"iterations": iterations, "solver_status": solver_status},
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
        duals = {} if self._duals is None else {"lam_x0": column(self._duals[0]), "lam_g0": column(self._duals[1])}
        # the warm-start options only where there is a previous primal-dual point to start from
        solver = tr.warm_solver if duals and tr.warm_solver is not None else tr.solver
        args = {"x0": tr.pack(U0, X0, S0), "lbx": tr.lbw, "ubx": tr.ubw, "lbg": lbg, "ubg": ubg, "p": p}
        return self._backend.solve(solver, **{k: column(v) for k, v in args.items()}, **duals)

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


class _ActionStarts:
    """Best first input over a finite action set, by the first-step expected cost.

    The state part of the stage cost is evaluated over the actions by the embedding's own
    evaluator (or along the model), the input part exactly: the same split as the NLP, ranked
    by the seeder the continuous-u controller uses.
    """

    def __init__(self, problem: MPCProblem, actions: Any) -> None:
        self.problem = pb = problem
        self.transcription: Transcription | None = None
        values = make_action_values(
            pb.model, actions=actions, cost=pb.stage_cost.state_part, n_reference=pb.n_reference, box=pb.input_box
        )
        self.seeder = ActionSeeder(values, pb.stage_cost.input_part)
        self.actions = values.actions

    def improve(
        self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None, U: np.ndarray, X: np.ndarray,
        S: np.ndarray, p: np.ndarray, cold: bool,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The guess (U, X) with its first input replaced by the best action where that helps."""
        if not cold and self.problem.horizon > 1:
            return U, X
        best, J = self.seeder.best(x, reference[0], weights)
        if best.size == 0:  # no action has a finite cost here: keep the guess
            return U, X
        j = int(best[0])
        if not cold:
            tr = self.transcription
            if tr.first_step_cost(tr.pack(U, X, S), p) <= J[j]:
                return U, X
        U = U.copy()
        U[0] = self.actions[j]
        return U, self.problem.prediction.rollout(x, U)[1:]
