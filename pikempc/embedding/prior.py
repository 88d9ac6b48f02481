"""Adapter giving every kind of prior model one numeric and one symbolic interface."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import to_dm, to_numpy
from ..base.errors import NonFiniteError, ShapeError, ValidationError
from ..tools.discrete_model import DiscreteModel

__all__ = ["Prior", "as_prior"]


class Prior:
    """A prior ``f~(x, u)`` evaluated on numpy batches and, where possible, on CasADi symbols.

    Parameters
    ----------
    numeric : callable
        ``numeric(X, U) -> array of shape (n, n_outputs)`` for X (n, n_states), U (n, n_inputs).
    symbolic : callable, optional
        ``symbolic(x, u) -> CasADi column``; None when the prior is numeric only.
    dimensions : tuple of int, optional
        ``(n_states, n_inputs)`` the prior expects, when known.
    """

    def __init__(
        self,
        numeric: Callable[[np.ndarray, np.ndarray], Any],
        symbolic: Callable[[Any, Any], Any] | None = None,
        dimensions: tuple[int, int] | None = None,
    ):
        self._numeric = numeric
        self._symbolic = symbolic
        self.dimensions = dimensions

    def check_dimensions(self, n_states: int, n_inputs: int) -> None:
        """Raise ShapeError unless data with these column counts fits the prior."""
        if self.dimensions is None or self.dimensions == (n_states, n_inputs):
            return
        want_x, want_u = self.dimensions
        which, want, got = ("X", want_x, n_states) if want_x != n_states else ("U", want_u, n_inputs)
        raise ShapeError(f"{which}: expected {want} columns (the prior's {'states' if which == 'X' else 'inputs'}), got {got}")

    @property
    def has_symbolic(self) -> bool:
        return self._symbolic is not None

    def __call__(
        self, x: np.ndarray, u: np.ndarray, n_outputs: int | None = None, targets: str | None = None, finite: bool = True
    ) -> np.ndarray:
        """Validated prior predictions, array of shape (n, n_outputs).

        ``targets`` names the data the predictions are compared with (e.g. ``"Y"``): a column
        mismatch is then reported as that argument's error. With ``finite=False`` non-finite
        predictions are returned as they are (a control step excludes those actions) instead of
        raising ``NonFiniteError``.
        """
        n = x.shape[0]
        try:
            raw = self._numeric(x, u)
        except Exception as exc:  # noqa: BLE001 - any failure of user code is reported with context
            # keep the specific type of our own errors (ShapeError, NonFiniteError) for callers
            kind = type(exc) if isinstance(exc, ValidationError) else ValidationError
            raise kind(f"prior: calling it on X of shape {x.shape} and U of shape {u.shape} failed: {exc}") from exc
        out = np.asarray(raw, dtype=np.float64)
        if out.ndim == 1 and n_outputs is not None and out.shape[0] == n * n_outputs:
            out = out.reshape(n, n_outputs)
        if targets is not None and n_outputs is not None and out.ndim == 2 and out.shape[0] == n and out.shape[1] != n_outputs:
            raise ShapeError(
                f"{targets}: expected {out.shape[1]} columns (the prior predicts {out.shape[1]} outputs, shape {out.shape}), "
                f"got {n_outputs} columns: give {targets} one column per prior output, or a prior predicting {n_outputs}"
            )
        if out.ndim != 2 or out.shape[0] != n or (n_outputs is not None and out.shape[1] != n_outputs):
            want = f"({n}, {n_outputs})" if n_outputs is not None else f"({n}, n_outputs)"
            raise ShapeError(f"prior: expected predictions of shape {want}, got shape {out.shape}")
        if finite and not np.all(np.isfinite(out)):
            row = int(np.argwhere(~np.isfinite(out))[0, 0])
            raise NonFiniteError(f"prior: returned non-finite values at row {row} (x={x[row].tolist()})")
        return out

    def symbolic(self, x: Any, u: Any) -> Any:
        """The prior on CasADi columns ``x`` and ``u``."""
        if self._symbolic is None:
            raise TypeError(
                "prior: a symbolic form is needed here; pass a DiscreteModel or a casadi.Function "
                "(x, u) -> y as the prior instead of a plain numeric callable"
            )
        return self._symbolic(x, u)


def as_prior(prior: Any) -> Prior | None:
    """Wrap a DiscreteModel, a ``casadi.Function`` of (x,), (x, u) or (x, u, p) with empty p, or a numeric callable."""
    if prior is None or isinstance(prior, Prior):
        return prior
    if isinstance(prior, DiscreteModel):
        return Prior(prior, prior.symbolic, (prior.n_states, prior.n_inputs))
    if isinstance(prior, ca.Function):
        if prior.n_in() == 3:
            if prior.numel_in(2):
                raise TypeError(
                    f"prior: a casadi.Function of (x, u, p) carries no default parameters, and its p has "
                    f"{prior.numel_in(2)} entries: pass the DiscreteModel itself (prior=model, which knows its "
                    "default parameters; model.with_parameters(...) for others), or a Function of (x, u)"
                )
            prior = _without_parameters(prior)
        if prior.n_in() not in (1, 2):
            raise TypeError(f"prior: expected a casadi.Function of (x,), (x, u) or (x, u, p) with empty p, got one with {prior.n_in()} inputs")
        sizes = [prior.numel_in(i) for i in range(prior.n_in())] + [0]
        return Prior(_FunctionNumeric(prior), _FunctionSymbolic(prior), (sizes[0], sizes[1]))
    if callable(prior):
        return Prior(prior)
    raise TypeError(f"prior: expected None, a DiscreteModel, a casadi.Function or a callable, got {type(prior).__name__}")


def _without_parameters(function: ca.Function) -> ca.Function:
    """A Function of (x, u, p) with an empty p as a Function of (x, u)."""
    x, u = ca.MX.sym("x", function.sparsity_in(0)), ca.MX.sym("u", function.sparsity_in(1))
    return ca.Function(f"{function.name()}_prior", [x, u], [function(x, u, ca.DM(0, 1))], ["x", "u"], [function.name_out(0)])


class _FunctionSymbolic:
    """A ``casadi.Function`` of (x,) or (x, u) applied to CasADi columns (a class, so that it pickles)."""

    def __init__(self, function: ca.Function) -> None:
        self.function = function

    def __call__(self, x: Any, u: Any) -> Any:
        return self.function(x) if self.function.n_in() == 1 else self.function(x, u)


class _FunctionNumeric(_FunctionSymbolic):
    """The same Function on numpy batches, by one mapped call per batch size (cached, not pickled)."""

    def __init__(self, function: ca.Function) -> None:
        super().__init__(function)
        self._mapped: dict[int, ca.Function] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {"function": self.function}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["function"])

    def __call__(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        n = x.shape[0]
        if n not in self._mapped:
            self._mapped[n] = self.function.map(n)
        args = [to_dm(x)] if self.function.n_in() == 1 else [to_dm(x), to_dm(u)]
        return to_numpy(self._mapped[n](*args))
