"""Linearisation of a model or an embedding's mean prediction, and the LQR terminal cost (python-control).

:func:`linearize` differentiates the one-step prediction ``x+ = f(x, u)`` (a DiscreteModel's
step, or a fitted embedding's symbolic mean prediction) with CasADi and returns ``(A, B)`` and a
discrete-time ``control.StateSpace``. :func:`lqr_terminal_cost` builds ``V(x) = (x - x*)^T P (x - x*)``
with ``P`` from ``control.dlqr`` at an equilibrium ``(x*, u*)`` of the prediction.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_point
from .prediction import PredictionModel

__all__ = ["Linearization", "linearize", "lqr_terminal_cost", "EQUILIBRIUM_TOL"]

#: Largest ``|f(x*, u*) - x*|`` (infinity norm) accepted as an equilibrium.
EQUILIBRIUM_TOL = 1e-6


class Linearization(NamedTuple):
    """``x+ ~ f(x*, u*) + A (x - x*) + B (u - u*)``.

    Attributes
    ----------
    A : ndarray of shape (n_states, n_states)
    B : ndarray of shape (n_states, n_inputs)
    system : control.StateSpace
        ``(A, B, I, 0)``, discrete time (``dt`` the model's, True when unknown).
    """

    A: np.ndarray
    B: np.ndarray
    system: control.StateSpace


def _prediction(source: Any) -> PredictionModel:
    return source if isinstance(source, PredictionModel) else PredictionModel(source)


def linearize(source: Any, x: Any, u: Any) -> Linearization:
    """Jacobians of the one-step prediction at ``(x, u)``.

    Parameters
    ----------
    source : DiscreteModel or KernelEmbedding (or PredictionModel)
        A controlled model, or a fitted embedding of next states (its symbolic mean prediction).
    x : array_like of shape (n_states,)
    u : array_like of shape (n_inputs,)

    Returns
    -------
    Linearization
        ``A, B, system = linearize(...)``.
    """
    pred = _prediction(source)
    xp = as_point(x, "x", pred.n_states)
    up = as_point(u, "u", pred.n_inputs)
    xs, us = ca.SX.sym("x", pred.n_states), ca.SX.sym("u", pred.n_inputs)
    nxt = pred.mean(xs, us)
    jac = ca.Function("jacobians", [xs, us], [ca.jacobian(nxt, xs), ca.jacobian(nxt, us)])
    A, B = (np.asarray(m.full(), dtype=np.float64) for m in jac(xp, up))
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValidationError(f"x, u: the prediction's Jacobians are not finite at x={xp.tolist()}, u={up.tolist()}")
    import control  # imported when used: python-control takes most of a second to import

    dt = getattr(pred.source, "dt", None)
    system = control.ss(A, B, np.eye(pred.n_states), np.zeros((pred.n_states, pred.n_inputs)), True if dt is None else dt)
    return Linearization(A, B, system)


def _weight(value: Any, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ShapeError(f"{name}: expected a ({n}, {n}) matrix or {n} diagonal entries, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name}: expected finite entries")
    return 0.5 * (arr + arr.T)


def lqr_terminal_cost(source: Any, state: Any, input: Any, Q: Any, R: Any) -> tuple[Callable[[Any, Any], Any], np.ndarray]:
    """``V(x, r) = (x - x*)^T P (x - x*)`` with ``P`` from ``control.dlqr(A, B, Q, R)`` at ``(x*, u*)``.

    Parameters
    ----------
    source : DiscreteModel or KernelEmbedding (or PredictionModel)
    state, input : array_like of shape (n_states,), (n_inputs,)
        The target ``x*`` and its equilibrium input ``u*``: ``f(x*, u*) = x*`` must hold to
        :data:`EQUILIBRIUM_TOL`, else a ValidationError.
    Q, R : array_like
        LQR weights (matrices, or the diagonals).

    Returns
    -------
    (callable, ndarray)
        ``V(x, reference)`` on CasADi columns (the reference is ignored) and ``P``.
    """
    pred = _prediction(source)
    xs = as_point(state, "lqr_target state", pred.n_states)
    us = as_point(input, "lqr_target input", pred.n_inputs)
    residual = float(np.max(np.abs(pred.next_state(xs, us) - xs)))
    if not residual <= EQUILIBRIUM_TOL:
        raise ValidationError(
            f"terminal_cost='lqr': the plant has no equilibrium at the target: |f(x*, u*) - x*| = {residual:.3g} > "
            f"{EQUILIBRIUM_TOL:g} at x*={xs.tolist()}, u*={us.tolist()}; give an equilibrium (state, input) as lqr_target"
        )
    A, B, _ = linearize(pred, xs, us)
    Qm, Rm = _weight(Q, pred.n_states, "lqr_weights Q"), _weight(R, pred.n_inputs, "lqr_weights R")
    import control  # imported when used (see linearize)

    try:
        _, P, _ = control.dlqr(A, B, Qm, Rm)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument, control.ControlDimension) as exc:
        raise ValidationError(f"terminal_cost='lqr': control.dlqr failed at the target (stabilisable? Q >= 0, R > 0?): {exc}") from None
    P = 0.5 * (np.asarray(P) + np.asarray(P).T)
    P_dm, x_dm = ca.DM(P), ca.DM(xs)

    def terminal(x: Any, reference: Any) -> Any:
        return ca.bilin(P_dm, x - x_dm, x - x_dm)

    return terminal, P
