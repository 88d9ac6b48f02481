r"""The continuous-u controller: the embedded cost minimised over the input box by an NLP solver.

The embedding's expected cost ``J(u)`` (:class:`~pikempc.EmbeddedCost`, in the embedding's form:
:math:`a(z)^\top K(x, u) + c(\tilde f(x, u); z)` in the paper form, PAPER.md section 4; the residual
form of section 6 by default) is built once as a CasADi SX expression of ``u``, with the state ``x``,
the reference ``z`` and (paper form) the sample weights ``a(z)`` as NLP parameters. Each step warm-starts the
solver from the best action of an :class:`~pikempc.control.ActionSetController` (J is nonconvex
in u) and never returns an input whose embedded cost is above that action's.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import ValidationError
from ..base.symbolic_arrays import relabelled, subset
from ..base.validation import as_int, check_kwargs_empty
from ..blocks.spaces import InputBox
from ..embedding import EmbeddedCost, KernelEmbedding
from ..embedding.data_parameters import DataParameters, ParameterColumn
from ..tools.costs import as_cost
from .action_set import ActionSetController
from .action_values import EmbeddedActionValues, as_actions
from .seeding import ActionSeeder
from .protocol import NONFINITE, OPTIMAL, SOLVER_FAILED, WORSE_THAN_ACTION, ControllerBase, ControlStep, StepInfo
from .solvers import NLP_SOLVERS, nlp_backend

__all__ = ["ContinuousController", "NLP_SOLVERS"]


class ContinuousController(ControllerBase):
    """Minimise the embedded cost over the continuous input box, warm-started from the best action.

    Parameters
    ----------
    warm_start : ActionSetController
        An unconstrained action-set controller on a fitted :class:`~pikempc.KernelEmbedding`;
        its best action starts the NLP and is the fallback. Its cost is reused.
    box : InputBox or (low, high), optional
        Input bounds (a bound may be infinite); default the box of the action set (``ActionSet.box``).
    cost : Cost or callable, optional
        CasADi form ``c(y, reference)`` of the warm start's cost. Needed only when that cost is a
        numeric callable (a :class:`~pikempc.Cost` provides its own); checked against it on the samples.
    solver : {"ipopt", "sqpmethod"}
    solver_options : dict, optional
        Options merged into the ``nlpsol`` options (e.g. ``{"ipopt.max_iter": 50}``).
    jit : bool, default False
        Compile the NLP's functions with CasADi's JIT (a C compiler is needed; build takes seconds).
    n_starts : int, default 1
        Number of best actions used as starting points (the best answer is kept).
    tolerance : float, default 1e-9
        The NLP answer is accepted when ``J(u*) <= J(best action) + tolerance``.

    Notes
    -----
    Per-step fallback to the best action: when the solver reports failure (status
    ``"solver_failed"``, the solver's own status in ``details["solver_status"]``) or when it
    converges to a worse point (status ``"worse_than_action"``). Actions of non-finite
    embedded cost are not used as starts; when none is finite the warm start's
    ``fallback_index`` action is returned with status ``"nonfinite"`` and cost NaN.
    ``details`` hold ``action_cost``, ``iterations``, ``solver_status`` and ``n_nonfinite``.
    """

    def __init__(
        self,
        warm_start: ActionSetController,
        *,
        box: InputBox | None = None,
        cost: Any = None,
        solver: str = "ipopt",
        solver_options: dict[str, Any] | None = None,
        jit: bool = False,
        n_starts: int = 1,
        tolerance: float = 1e-9,
        **kwargs: Any,
    ) -> None:
        check_kwargs_empty(kwargs, "ContinuousController()")
        if not isinstance(warm_start, ActionSetController):
            raise TypeError(f"warm_start: expected an ActionSetController, got {type(warm_start).__name__}")
        if warm_start.use_lp:
            raise ValidationError("warm_start: expected an unconstrained (argmin) ActionSetController, got one solving an LP")
        values = warm_start.values
        if not isinstance(values, EmbeddedActionValues):
            raise TypeError("warm_start: expected an action-set controller on a fitted KernelEmbedding, got one on a model")
        self._backend = nlp_backend(solver)
        n_starts = as_int(n_starts, "n_starts", minimum=1, maximum=warm_start.n_actions)
        box = InputBox.coerce(box, "box", warm_start.n_inputs)
        if box is None:
            box = warm_start.source_box
        if box is None:
            raise ValidationError("box: expected an InputBox (the action set has none), got None")
        as_actions(warm_start.actions, warm_start.n_inputs, box)  # every warm start must be feasible
        self.warm_start, self.box, self.solver_name = warm_start, box, solver
        self.n_states, self.n_inputs, self.n_reference = warm_start.n_states, warm_start.n_inputs, warm_start.n_reference
        self.n_starts, self.tolerance = int(n_starts), float(tolerance)
        if cost is None and not values.cost.has_symbolic:
            raise TypeError(
                "cost: the warm start's cost is a numeric callable; pass its CasADi form as cost=lambda y, reference: ..."
            )
        #: The embedded cost (the embedding's own); its ``function(x, u, reference, weights) -> J`` is the NLP objective.
        self.embedded_cost: EmbeddedCost = values.embedded
        if cost is not None:
            self.embedded_cost = values.embedding.embed(as_cost(cost, self.n_reference))
            self.embedded_cost.check_same(values.embedded)
        self._seeder = ActionSeeder(values)
        self._nlp_options = self._backend.options("one_step", solver_options, jit=jit)
        #: How many times the NLP was built: once, and again only after an embedding update whose
        #: data do not fit its parameters (:mod:`pikempc.embedding.data_parameters`).
        self.n_builds = 0
        self._build_nlp()

    def _data_arrays(self) -> dict[str, Any] | None:
        """The embedding's and the embedded cost's data (``cost.<name>``) as named arrays, or None."""
        arrays = self.embedding.symbolic_arrays()
        return None if arrays is None else {**arrays, **relabelled("cost", self.embedded_cost.symbolic_arrays(), {})}

    def _build_nlp(self, grow_from: DataParameters | None = None) -> None:
        """The NLP over u of the embedded cost, the embedding's data as parameters (constants for a kernel without
        symbolic arrays: then again after every update; else again only when an update outgrows ``grow_from``)."""
        ec, emb = self.embedded_cost, self.embedding
        ec.sync()
        arrays = self._data_arrays()
        self._data = None if arrays is None else DataParameters.for_embedding(arrays, ca.SX.sym, emb, grow_from)
        forms = None if self._data is None else self._data.symbols
        n_weights = ec.n_weights if self._data is None or not ec.n_weights else self._data.capacity["features"]
        self._params = ParameterColumn(self.n_states + self.n_reference + n_weights, np.zeros(0) if self._data is None else self._data.values(arrays))
        x, u = ca.SX.sym("x", self.n_states), ca.SX.sym("u", self.n_inputs)
        reference, a = ca.SX.sym("reference", self.n_reference), ca.SX.sym("weights", n_weights)
        terms = emb.symbolic_terms(x, u, forms)
        J = ec.expression(x, u, reference, a, terms, None if forms is None else subset("cost", forms))
        p = ca.vertcat(x, reference, a, *([] if self._data is None else [self._data.vector]))
        self.nlp = self._backend.build("continuous_u", {"x": u, "p": p, "f": J}, self._nlp_options)
        #: ``(u, p) -> J``: the NLP's objective, for the costs of the starts and of the answer.
        self._objective = ca.Function("continuous_u_cost", [u, p], [J])
        self._nlp_version = emb.data_version_
        self.n_builds += 1

    def _follow_update(self) -> None:
        """After an embedding update: its data into the NLP's parameters, or a rebuild when they do not fit."""
        values = None if self._data is None else self._data.values(self._data_arrays())
        if values is None:
            self._build_nlp(grow_from=self._data)
        else:
            self._params, self._nlp_version = ParameterColumn(self._params.n_head, values), self.embedding.data_version_

    def _parameters(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray) -> ca.DM:
        if self._data is not None and weights.size:
            weights = self._data.padded(weights, "features")
        return self._params(np.concatenate([x, reference, weights]))

    def __getstate__(self) -> dict[str, Any]:
        # the built NLP (tens of MB of serialised CasADi Functions) is rebuilt on unpickling
        return {k: v for k, v in vars(self).items() if k not in ("nlp", "_nlp_version", "_objective", "_data", "_params")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        vars(self).update(state)
        self._build_nlp()

    @property
    def embedding(self) -> KernelEmbedding | None:
        """The embedding whose cost is minimised (the warm start's)."""
        return self.warm_start.embedding

    def reset(self) -> None:
        super().reset()
        self.warm_start.reset()

    def _step(self, x: np.ndarray, t: int, reference: np.ndarray) -> ControlStep:
        start = time.perf_counter()
        if self._nlp_version != self.embedding.data_version_:
            self._follow_update()
        weights = self.embedded_cost.weights_at(reference)
        order, J_actions = self._seeder.best(x, reference, weights, self.n_starts)
        n_usable = int(np.count_nonzero(np.isfinite(J_actions)))
        if order.size == 0:
            j = self.warm_start.fallback_index
            details = {"action_index": j, "action_cost": float("nan"), "iterations": 0, "solver_status": "", "n_nonfinite": self.warm_start.n_actions}
            info = StepInfo(NONFINITE, float("nan"), time.perf_counter() - start, True, details)
            return ControlStep(self.warm_start.actions[j].copy(), info)
        best_action = self.warm_start.actions[order[0]]
        params = self._parameters(x, reference, weights)
        action_cost = float(self._objective(best_action, params))
        best_u, best_J, status, iterations = best_action, action_cost, WORSE_THAN_ACTION, 0
        solver_status = ""
        for j in order:
            sol = self._backend.solve(self.nlp, x0=self.warm_start.actions[j], lbx=self.box.low, ubx=self.box.high, p=params)
            iterations += sol.iterations
            solver_status = sol.status
            if not sol.success or sol.x is None:
                if status != OPTIMAL:
                    status = SOLVER_FAILED
                continue
            u = np.clip(sol.x, self.box.low, self.box.high)
            J_u = float(self._objective(u, params))
            if np.isfinite(J_u) and J_u <= best_J + self.tolerance:
                best_u, best_J, status = u, min(J_u, best_J), OPTIMAL
        fallback = status != OPTIMAL
        details = {
            "action_index": int(order[0]),
            "action_cost": action_cost,
            "iterations": iterations,
            "solver_status": solver_status,
            "n_nonfinite": self.warm_start.n_actions - n_usable,
        }
        info = StepInfo(status, best_J, time.perf_counter() - start, fallback, details)
        return ControlStep(np.array(best_u, dtype=np.float64), info)
