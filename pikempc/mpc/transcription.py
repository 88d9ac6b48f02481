r"""Multiple-shooting transcription of an :class:`~pikempc.mpc.MPCProblem` into one CasADi NLP.

Decision variables ``w = [vec(U), vec(X), s]``: inputs ``u_0..u_{H-1}`` (n_inputs x H), predicted
states ``x_1..x_H`` (n_states x H) and the slacks of soft constraints. Parameters
``p = [x_0, vec(R), a, u_prev]``: the current state, the H reference rows (n_reference x H), with an
embedding the first-step feature weights ``a`` of the embedded stage cost (n_features; from
:attr:`Transcription.first_step`), and with an ``input_change_penalty`` the previous input and a
flag (0 on the first step of a run); then the embedding's data (its samples or landmarks,
coefficients and the embedded costs' bases, zero padded to a capacity: :attr:`Transcription.data`),
which an update refills without a new NLP (:meth:`Transcription.refresh`). The embedding's symbolic terms ``(K(x_0, u_0), f~(x_0, u_0))``
are built once and shared by the first-step embedded cost, the first mean prediction and the
first-step chance constraints. Everything is SX (MX with ``symbolic="MX"``), built once;
each control step only calls the solver with new numbers. The transcription builds no solver:
:class:`~pikempc.mpc.MPCController` builds them from :attr:`Transcription.nlp` through the
solver registry (:mod:`pikempc.control.solvers`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BufferedFunction, to_dm, to_numpy
from ..base.symbolic_arrays import SymbolicArray, relabelled, subset
from ..control.solvers import NLP_SOLVERS, nlp_backend
from ..embedding.data_parameters import DataParameters, ParameterColumn, StepParameters
from .problem import MPCProblem

__all__ = ["Transcription", "NLP_SOLVERS", "solver_options", "column"]


@dataclass
class _Layout:
    """Index bookkeeping of the decision vector, the constraints and the parameters."""

    n_w: int = 0
    n_g: int = 0
    lbw: list[np.ndarray] = field(default_factory=list)
    ubw: list[np.ndarray] = field(default_factory=list)
    lbg: list[np.ndarray] = field(default_factory=list)
    ubg: list[np.ndarray] = field(default_factory=list)
    #: per-step blocks ``(slice, n_per_step)`` of ``w`` and of ``g``: ``n_steps`` consecutive
    #: chunks of ``n_per_step`` entries, chunk ``k`` belonging to step ``k``
    w_blocks: list[tuple[slice, int]] = field(default_factory=list)
    g_blocks: list[tuple[slice, int]] = field(default_factory=list)
    #: per soft constraint ``(slack slice of w, its rows of g)``, entry i of one on row i of the other
    soft_rows: list[tuple[slice, slice]] = field(default_factory=list)

    def add_g(self, n: int, low: Any, high: Any) -> slice:
        self.lbg.append(np.broadcast_to(np.asarray(low, dtype=float), (n,)).copy())
        self.ubg.append(np.broadcast_to(np.asarray(high, dtype=float), (n,)).copy())
        out = slice(self.n_g, self.n_g + n)
        self.n_g += n
        return out


class Transcription:
    """The NLP of an MPC problem and the maps between it and arrays.

    Parameters
    ----------
    problem : MPCProblem
    symbolic : {"SX", "MX"}, default "SX"
        The CasADi expression type of the NLP. ``"SX"``: scalar operations; the embedding's
        samples become scalar operations per sample and step (its generated C code grows with
        M H: 15 MB at M = 500, H = 10), and building it is slow. ``"MX"``: the mean steps are
        dense matrix products on the data parameters, inline (:meth:`PredictionModel.mean_step`),
        whose code stays small; :class:`~pikempc.MPCController` always builds on MX
        (``examples/benchmark_mpc.py``, unicycle, M = 500, H = 10: builds of 0.02-0.03 s, against
        1.6-2.3 s on SX in an earlier run, and uncompiled median steps of 3.98 ms for RTI (with
        the former defaults: fresh Hessians, qrqp) and 7.56 ms for IPOPT, against 4.95 and 13.95 ms).
    grow_from : DataParameters, optional
        The data parameters of the NLP this one replaces because an update outgrew them: the
        capacities grow from theirs (:func:`~pikempc.embedding.data_parameters.grown`).

    Attributes
    ----------
    nlp : dict
        The NLP ``{"x": w, "p": p, "f": f, "g": g}`` (SX), for ``nlpsol``; bounds in
        :attr:`lbw`, :attr:`ubw`, :attr:`lbg`, :attr:`ubg`.
    solver : casadi.Function or None
        The ``nlpsol`` instance of cold solves (no previous solution). Set by the owning
        :class:`~pikempc.mpc.MPCController` (None until then); never built here.
    warm_solver : casadi.Function or None
        The ``nlpsol`` instance of warm solves (from a previous primal-dual solution), set by the
        owning controller when it has warm-start options; None otherwise.
    objective : casadi.Function
        ``(w, p) -> f``, to evaluate the cost of any plan (e.g. a fallback).
    chance_first : casadi.Function or None
        ``(w, p) -> (n_chance,)``: the first-step smoothed embedded probabilities.
    slack_index : slice
        Where the slacks are in ``w``.
    data : DataParameters or None
        The embedding's data as the last parameters (None: a model, or constants for a kernel
        without symbolic arrays); their current values :attr:`data_values`.
    """

    def __init__(self, problem: MPCProblem, *, symbolic: str = "SX", grow_from: DataParameters | None = None) -> None:
        if symbolic not in ("SX", "MX"):
            raise ValueError(f"symbolic: expected 'SX' or 'MX', got {symbolic!r}")
        self.problem = pb = problem
        self.symbolic = symbolic
        sym = getattr(ca, symbolic).sym
        pred = pb.prediction
        H, n_x, n_u, n_r = pb.horizon, pb.n_states, pb.n_inputs, pb.n_reference
        self.H, self.n_x, self.n_u, self.n_r = H, n_x, n_u, n_r
        #: The embedded first-step state cost ``E[l(y, 0, r_0)]`` (None with a model as prediction).
        self.first_step = pred.embed(pb.stage_cost.state_part)
        self.chance_distance: list[ca.Function] = [c.distance_function(n_x) for c in pb.chance_constraints]
        # the chance constraints' smoothed indicators, embedded (None for a model)
        self._chance_costs = [pred.embed(c.smoothed_cost(d)) for c, d in zip(pb.chance_constraints, self.chance_distance)]
        arrays = self.data_arrays()
        #: The embedding's data as parameters (:class:`~pikempc.embedding.data_parameters.DataParameters`; None with a
        #: model or a kernel without symbolic arrays, whose data are then constants).
        self.data = None if arrays is None else DataParameters.for_embedding(arrays, sym, pred.source, grow_from)
        forms = None if self.data is None else self.data.symbols
        n_features = 0 if self.first_step is None else self.first_step.n_weights
        #: Entries of the first-step weights ``a`` (the features' capacity in the paper form, else 0).
        self.n_weights = n_features if forms is None or not n_features else self.data.capacity["features"]
        mean = pred.mean_step(symbolic, self.data)
        xs, us = sym("x", n_x), sym("u", n_u)
        # (x, u, data) -> the mean next state, into buffers: the shift of the warm start calls it every step
        self._next_state = BufferedFunction(ca.Function("next_state", [xs, us, *([] if self.data is None else [self.data.vector])], [mean(xs, us)]))
        U, X = sym("U", n_u, H), sym("X", n_x, H)
        x0, R, a = sym("x0", n_x), sym("R", n_r, H), sym("a", self.n_weights)
        lay = _Layout()
        low = np.full(n_u, -np.inf) if pb.input_box is None else pb.input_box.low
        high = np.full(n_u, np.inf) if pb.input_box is None else pb.input_box.high
        lay.lbw += [np.tile(low, H), np.full(n_x * H, -np.inf)]
        lay.ubw += [np.tile(high, H), np.full(n_x * H, np.inf)]
        lay.n_w = (n_u + n_x) * H
        self.u_index, self.x_index = slice(0, n_u * H), slice(n_u * H, (n_u + n_x) * H)
        lay.w_blocks += [(self.u_index, n_u), (self.x_index, n_x)]
        slacks: list[Any] = []
        g: list[Any] = []
        f: Any = 0

        def slack(n: int, name: str, per_step: int) -> Any:
            s = sym(name, n)
            slacks.append(s)
            lay.lbw.append(np.zeros(n))
            lay.ubw.append(np.full(n, np.inf))
            lay.w_blocks.append((slice(lay.n_w, lay.n_w + n), per_step))
            lay.n_w += n
            return s

        def g_block(start: int, per_step: int) -> None:
            lay.g_blocks.append((slice(start, lay.n_g), per_step))

        # --- first step: embedded cost, mean prediction and chance constraints share the terms
        # (K(x0, u0), f~(x0, u0)), built once
        u0 = U[:, 0]
        terms = pred.terms(x0, u0, forms)
        x1_mean = pred.mean_expression(x0, u0, terms, forms)
        if self.first_step is not None:
            first = None if forms is None else subset("first_step", forms)
            f = f + self.first_step.expression(x0, u0, R[:, 0], a, terms, first) + pb.stage_cost.input_part(u0, R[:, 0])
        else:
            f = f + pb.stage(X[:, 0], u0, R[:, 0])
        f_first = f
        for k in range(1, H):
            f = f + pb.stage(X[:, k], U[:, k], R[:, k])
        if pb.terminal is not None:
            f = f + pb.terminal(X[:, H - 1], R[:, H - 1])
        # --- penalty on input changes: u_0 against the previous input (parameters u_prev and
        # has_prev, 0 on the first step of a run), then the differences along the plan
        self.n_change = 0 if pb.input_change_penalty is None else n_u + 1
        u_prev = sym("u_prev", self.n_change)
        if self.n_change:
            wc = ca.DM(pb.input_change_penalty)
            f = f + u_prev[n_u] * ca.dot(wc, (u0 - u_prev[:n_u]) ** 2)
            for k in range(1, H):
                f = f + ca.dot(wc, (U[:, k] - U[:, k - 1]) ** 2)

        # --- dynamics (multiple shooting)
        g.append(X[:, 0] - x1_mean)
        for k in range(1, H):
            g.append(X[:, k] - mean(X[:, k - 1], U[:, k]))
        self.dynamics_index = lay.add_g(n_x * H, 0.0, 0.0)
        lay.g_blocks.append((self.dynamics_index, n_x))

        # --- input rate: u_0 against the previous input (bounds set per step), then differences
        self.rate_first_index = None
        if pb.input_rate is not None:
            g.append(u0)
            self.rate_first_index = lay.add_g(n_u, -np.inf, np.inf)
            for k in range(1, H):
                g.append(U[:, k] - U[:, k - 1])
                lay.add_g(n_u, -pb.input_rate, pb.input_rate)
            g_block(self.rate_first_index.start, n_u)  # row k: u_k against u_{k-1}

        # --- state constraints on x_1..x_H (exact-penalty slacks unless hard)
        h_values: list[Any] = []
        for c in pb.state_constraints:
            h = c.casadi_function(n_x)
            m = h.numel_out(0)
            s = None if c.hard else slack(m * H, f"s_{c.name}", m)
            start = lay.n_g
            for k in range(H):
                value = h(X[:, k])
                h_values.append(value)
                if s is not None:
                    sk = s[k * m : (k + 1) * m]
                    value = value - sk
                    f = f + c.penalty * (ca.sum1(sk) + ca.sumsqr(sk))
                g.append(value)
                lay.add_g(m, -np.inf, 0.0)
            g_block(start, m)
            if s is not None:
                lay.soft_rows.append((lay.w_blocks[-1][0], slice(start, lay.n_g)))

        # --- chance constraints
        first: list[Any] = []
        for i, (c, dist, smoothed) in enumerate(zip(pb.chance_constraints, self.chance_distance, self._chance_costs)):
            if smoothed is not None:
                mine = None if forms is None else subset(f"chance{i}", forms)
                b = column(smoothed.weights()) if mine is None else mine.get("weights", ca.DM(0, 1))
                prob = smoothed.expression(x0, u0, ca.DM(0, 1), b, terms, mine)
            else:
                prob = c.smoothed(X[:, 0], dist)
            first.append(prob)
            n_rows = H if c.steps == "all" else 1
            s = slack(n_rows, f"s_{c.name}", 1) if c.soft else None
            rows = [prob] + [c.smoothed(X[:, k], dist) for k in range(1, n_rows)]
            start = lay.n_g
            for k, value in enumerate(rows):
                if s is not None:
                    value = value - s[k]
                    f = f + c.penalty * (s[k] + s[k] ** 2)
                g.append(value)
                lay.add_g(1, -np.inf, c.delta)
            g_block(start, 1)  # row 0 the embedded expectation, rows 1.. the mean tightening
            if s is not None:
                lay.soft_rows.append((lay.w_blocks[-1][0], slice(start, lay.n_g)))

        w = ca.vertcat(ca.vec(U), ca.vec(X), *slacks)
        p = ca.vertcat(x0, ca.vec(R), a, u_prev, *([] if self.data is None else [self.data.vector]))
        self.slack_index = slice((n_u + n_x) * H, lay.n_w)
        self.n_w, self.n_g, self.n_p = lay.n_w, lay.n_g, p.numel()
        self._take_data(np.zeros(0) if self.data is None else self.data.values(arrays))
        #: per-step blocks ``(slice, n_per_step)`` of ``w`` (inputs, states, every slack vector) and of
        #: ``g`` (dynamics, rate, state-constraint and chance rows); together they cover ``w`` and ``g``
        self.w_blocks, self.g_blocks = tuple(lay.w_blocks), tuple(lay.g_blocks)
        self.soft_rows = tuple(lay.soft_rows)
        self.lbw, self.ubw = np.concatenate(lay.lbw), np.concatenate(lay.ubw)
        self.lbg = np.concatenate(lay.lbg) if lay.lbg else np.zeros(0)
        self.ubg = np.concatenate(lay.ubg) if lay.ubg else np.zeros(0)
        g_all = ca.vertcat(*g)
        self.objective = ca.Function("mpc_objective", [w, p], [f], ["w", "p"], ["f"])
        self._objective = BufferedFunction(self.objective)
        #: ``(w, p) -> J0``: the first-step (embedded) cost of a plan.
        self.first_cost = ca.Function("mpc_first_cost", [w, p], [f_first], ["w", "p"], ["J0"])
        self.constraints = ca.Function("mpc_constraints", [w, p], [g_all], ["w", "p"], ["g"])
        #: ``(w, p) -> h``: every state constraint's ``h(x_k)`` on the plan's states (None without state constraints).
        self.state_values = ca.Function("state_values", [w, p], [ca.vertcat(*h_values)], ["w", "p"], ["h"]) if h_values else None
        self.chance_first = ca.Function("chance_first", [w, p], [ca.vertcat(*first)], ["w", "p"], ["prob"]) if first else None
        self.nlp: dict[str, Any] = {"x": w, "p": p, "f": f, "g": g_all}
        self.solver: Any = None
        self.warm_solver: Any = None

    def __getstate__(self) -> dict[str, Any]:
        # SX expressions do not pickle outside a casadi context: keep the NLP as its Functions
        return {k: v for k, v in vars(self).items() if k != "nlp"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        vars(self).update(state)
        sym = getattr(ca, state.get("symbolic", "SX")).sym
        w, p = sym("w", self.objective.sparsity_in(0)), sym("p", self.objective.sparsity_in(1))
        self.nlp = {"x": w, "p": p, "f": self.objective(w, p), "g": self.constraints(w, p)}

    # ---------------------------------------------------------------- data
    def data_arrays(self) -> dict[str, Any] | None:
        """The embedding's current data as named arrays (:meth:`KernelEmbedding.symbolic_arrays`, the
        first-step cost's as ``first_step.<name>``, chance constraint i's with its weights as
        ``chance<i>.<name>``), or None (a model, or a kernel without symbolic arrays)."""
        pb = self.problem
        arrays = pb.prediction.source.symbolic_arrays() if pb.prediction.is_embedding else None
        if arrays is None:
            return None
        arrays.update(relabelled("first_step", self.first_step.symbolic_arrays(), {}))
        for i, smoothed in enumerate(self._chance_costs):  # their weights take no reference: data too
            weights = {"weights": SymbolicArray(smoothed.weights(), rows="features")} if smoothed.n_weights else {}
            arrays.update(relabelled(f"chance{i}", {**smoothed.symbolic_arrays(), **weights}, {}))
        return arrays

    def refresh(self) -> bool:
        """Take the embedding's data after an update into :attr:`data_values`: True, or False when
        they no longer fit the NLP (another structure, or more than its capacity: rebuild it)."""
        values = None if self.data is None else self.data.values(self.data_arrays())
        if values is None:
            return False
        self._take_data(values)
        return True

    def _take_data(self, values: np.ndarray) -> None:
        self._p = ParameterColumn(self.n_p - values.size, values)

    @property
    def data_values(self) -> np.ndarray:
        """The current values of :attr:`data` (the last entries of ``p``), flat."""
        return self._p.values

    def next_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The prediction's mean next state (n_states,) of ``x`` (n_states,) and ``u`` (n_inputs,), on :attr:`data_values`."""
        return self._next_state(x, u, *([] if self.data is None else [self.data_values]))

    # ---------------------------------------------------------------- packing
    def padded_weights(self, weights: np.ndarray | None) -> np.ndarray:
        """First-step weights (n_features,) with zeros up to :attr:`n_weights` (None: all zeros)."""
        if self.data is None:
            return np.zeros(0) if weights is None else weights
        return self.data.padded(weights, "features")[: self.n_weights]

    def parameters(self, x0: np.ndarray, reference: np.ndarray, weights: np.ndarray | None, u_prev: np.ndarray | None = None) -> ca.DM:
        """``p`` (a CasADi column) for a state (n_states,), reference rows (H, n_reference), weights
        (n_features,; zero padded to :attr:`n_weights`) and the previous input (n_inputs,; None on
        the first step), used by ``input_change_penalty``; the embedding's data follow (:attr:`data_values`)."""
        return self.step_parameters(x0, reference, weights, u_prev).dm

    def step_parameters(self, x0: np.ndarray, reference: np.ndarray, weights: np.ndarray | None, u_prev: np.ndarray | None = None) -> StepParameters:
        """:meth:`parameters` as :class:`~pikempc.embedding.data_parameters.StepParameters` (CasADi built only if asked for)."""
        parts = [x0, reference.reshape(self.H, self.n_r).ravel()]  # column k of R is row k: vec(R) = rows stacked
        if self.n_weights:
            parts.append(self.padded_weights(weights))
        if self.n_change:
            parts += [np.zeros(self.n_u), [0.0]] if u_prev is None else [u_prev, [1.0]]
        return self._p.step(np.concatenate(parts))

    def pack(self, U: np.ndarray, X: np.ndarray, slacks: np.ndarray | None = None) -> np.ndarray:
        """``w`` from inputs (H, n_inputs), states x_1..x_H (H, n_states) and slacks."""
        n_s = self.slack_index.stop - self.slack_index.start
        s = np.zeros(n_s) if slacks is None else slacks
        return np.concatenate([U.ravel(), X.ravel(), s])

    def slacks(self, U: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The smallest slacks that make a plan feasible for its soft rows: ``max(h - bound, 0)``.

        ``h`` are the soft rows of ``g`` at the plan (inputs (H, n_inputs), states x_1..x_H
        (H, n_states)) with zero slacks and ``bound`` their upper bounds (0 for a state
        constraint, delta for a chance constraint); shape (n_slacks,).
        """
        n_s = self.slack_index.stop - self.slack_index.start
        out = np.zeros(n_s)
        if not self.soft_rows:
            return out
        g = to_numpy(self.constraints(column(self.pack(U, X, out)), column(p))).ravel()
        for w_rows, g_rows in self.soft_rows:
            start, stop = w_rows.start - self.slack_index.start, w_rows.stop - self.slack_index.start
            out[start:stop] = np.maximum(g[g_rows] - self.ubg[g_rows], 0.0)
        return out

    def cost(self, w: np.ndarray, p: np.ndarray) -> float:
        """The objective of a plan ``w`` at parameters ``p`` (numeric)."""
        return float(self._objective(w, p)[0])

    def first_step_cost(self, w: np.ndarray, p: np.ndarray) -> float:
        """The first-step (embedded) cost of a plan ``w`` at parameters ``p`` (numeric)."""
        return float(to_numpy(self.first_cost(column(w), column(p))).item())

    def state_violation(self, w: np.ndarray, p: np.ndarray) -> float:
        """The plan's largest state-constraint violation ``max(h(x_k), 0)`` over x_1..x_H and every row (0 without state constraints)."""
        if self.state_values is None:
            return 0.0
        return float(max(np.max(to_numpy(self.state_values(column(w), column(p)))), 0.0))

    def first_step_probabilities(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The first-step smoothed probabilities of the chance constraints, shape (n_chance,)."""
        if self.chance_first is None:
            return np.zeros(0)
        return to_numpy(self.chance_first(column(w), column(p))).ravel()

    def shift_primal(self, w: np.ndarray) -> np.ndarray:
        """``w`` shifted by one step: every per-step block (inputs, states, slacks) moved one step
        earlier, its last step repeated (the caller may replace the repeated last state)."""
        return _shift(w, self.w_blocks)

    def shift_duals(self, lam_x: np.ndarray, lam_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers of a solution shifted by one step, every per-step block of ``w`` and ``g``
        (dynamics, rate, state-constraint and chance rows) the same way as :meth:`shift_primal`."""
        return _shift(lam_x, self.w_blocks), _shift(lam_g, self.g_blocks)

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inputs (H, n_inputs), states x_1..x_H (H, n_states) and slacks from ``w``."""
        w = np.asarray(w, dtype=np.float64).ravel()
        U = w[self.u_index].reshape(self.H, self.n_u)
        X = w[self.x_index].reshape(self.H, self.n_x)
        return U, X, w[self.slack_index]


def column(v: Any) -> ca.DM:
    """A flat array as a CasADi column (n, 1), through :func:`~pikempc.base.casadi_bridge.to_dm` (a DM column as it
    is, :class:`~pikempc.embedding.data_parameters.StepParameters` as their CasADi form)."""
    if isinstance(v, ca.DM) and v.is_column():
        return v
    if isinstance(v, StepParameters):
        return v.dm
    return to_dm(np.reshape(np.asarray(v, dtype=np.float64), (1, -1)))


def _shift(v: np.ndarray, blocks: tuple[tuple[slice, int], ...]) -> np.ndarray:
    """Each block of ``n`` entries per step moved one step earlier, its last step repeated."""
    out = np.array(v, dtype=np.float64, copy=True).ravel()
    for block, n in blocks:
        b = out[block]
        if b.size > n:
            out[block] = np.concatenate([b[n:], b[-n:]])
    return out




def solver_options(solver: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Default MPC ``nlpsol`` options (quiet, no exception on failure, MPC tuning) merged with ``extra``.

    Kept for compatibility: ``nlp_backend(solver).options("mpc", extra)`` of :mod:`pikempc.control.solvers`.
    """
    return nlp_backend(solver).options("mpc", extra)
