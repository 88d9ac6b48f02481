"""A model's step (and optionally a cost of it) over a fixed finite action set, built once per model and action set."""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from .costs import Cost

__all__ = ["step_at_actions"]

#: Batched functions per model object: weakly keyed (a discarded model takes its functions
#: with it), then keyed by (action bytes, jit, cost form).
_CACHE: weakref.WeakKeyDictionary[Any, dict[tuple, ca.Function]] = weakref.WeakKeyDictionary()
_JIT_OPTIONS = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}}


def step_at_actions(
    step: Callable[[Any, Any], Any],
    n_states: int,
    actions: np.ndarray,
    owner: Any = None,
    jit: bool = False,
    cost: Cost | None = None,
) -> ca.Function:
    """SX function applying ``step(x, a_j)`` to every action ``a_j`` (rows of ``actions``).

    Without ``cost``: ``x (n_states,) -> Y (n_outputs, P)``. With a cost that has a quadratic
    form (a :class:`~pikempc.TrackingCost`): ``(x, reference) -> C (1, P)``, the cost of every
    predicted next state (fewer numbers to bring back to numpy, most of the per-step cost of a
    CasADi call here).

    The function depends only on the model, the actions and the cost, not on any data: it is
    cached with the ``owner`` model object (``step`` must be that model's step), so refitting
    an embedding does not rebuild it. ``jit=True`` compiles it with CasADi's JIT (seconds once;
    needs a C compiler).
    """
    form = None if cost is None else cost.quadratic
    if cost is not None and form is None:
        raise TypeError(f"cost: a fused batched cost needs a quadratic (tracking) cost, got {cost!r}")
    cost_key = None if form is None else (form.indices.tobytes(), form.weights.tobytes())
    key = (actions.shape, np.ascontiguousarray(actions).tobytes(), bool(jit), cost_key)
    cache = None
    if owner is not None:
        cache = _CACHE.setdefault(owner, {})
        if key in cache:
            return cache[key]
    x = ca.SX.sym("x", n_states)
    u = ca.SX.sym("u", actions.shape[1])
    one = ca.Function("one_step", [x, u], [step(x, u)])
    P = actions.shape[0]
    Y = one.map(P)(ca.repmat(x, 1, P), ca.DM(np.ascontiguousarray(actions.T)))
    opts = _JIT_OPTIONS if jit else {}
    if cost is None:
        fn = ca.Function("at_actions", [x], [Y], ["x"], ["Y"], opts)
    else:
        reference = ca.SX.sym("reference", cost.n_reference)
        C = cost.function(Y.shape[0]).map(P)(Y, ca.repmat(reference, 1, P))
        fn = ca.Function("cost_at_actions", [x, reference], [C], ["x", "reference"], ["C"], opts)
    if cache is not None:
        cache[key] = fn
    return fn
