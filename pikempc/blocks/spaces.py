"""Input spaces: a continuous input box and a finite action set inside it."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..base.errors import NonFiniteError, ShapeError, ValidationError
from ..base.validation import as_int, as_samples

__all__ = ["InputBox", "ActionSet"]


def _bounds(value: Any, name: str, n_dim: int | None = None) -> np.ndarray:
    """One bound vector of shape (n_dim,): numbers or +-inf, never NaN."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is not None and np.any(np.isnan(arr)):
        raise NonFiniteError(f"{name}: expected numbers or +-inf, got NaN in {value!r}")
    # shape checks on a finite stand-in; the infinite entries are kept
    checked = as_samples(value if arr is None else np.where(np.isinf(arr), 0.0, arr), name, n_dim=n_dim, allow_1d="point")
    return arr.reshape(checked.shape)[0]


class InputBox:
    """Box ``low <= u <= high`` of shape (n_inputs,); a bound may be infinite (an unbounded input).

    An unbounded dimension can be used by the continuous controllers and MPC, but not by
    :meth:`grid` or :meth:`sample` (they need finite bounds; pass ``low`` / ``high`` to ``grid``).

    Parameters
    ----------
    low, high : array_like of shape (n_inputs,)
        Lower and upper bounds, ``low <= high`` in every dimension; ``-inf`` / ``inf`` leave a
        dimension unbounded below / above (never NaN).

    Examples
    --------
    >>> box = InputBox([0.2, -10.1], [1.5, 10.1])
    >>> box.contains([[1.0, 0.0]])
    array([ True])
    """

    def __init__(self, low: Sequence[float], high: Sequence[float]) -> None:
        low_arr = _bounds(low, "low")
        high_arr = _bounds(high, "high", n_dim=low_arr.shape[0])
        if np.any(low_arr == np.inf) or np.any(high_arr == -np.inf):
            raise ValidationError(f"low, high: expected low < inf and high > -inf (a non-empty box), got low={low_arr.tolist()}, high={high_arr.tolist()}")
        if np.any(low_arr > high_arr):
            i = int(np.argmax(low_arr > high_arr))
            raise ValidationError(
                f"low, high: expected low <= high in every dimension, got low[{i}]={low_arr[i]} > high[{i}]={high_arr[i]}"
            )
        self.low, self.high = low_arr, high_arr

    @classmethod
    def coerce(cls, value: Any, name: str = "box", n_inputs: int | None = None) -> "InputBox | None":
        """``value`` as an InputBox: an InputBox, a pair ``(low, high)``, or None (returned as None).

        Parameters
        ----------
        value : InputBox, pair of array_like, or None
        name : str, default "box"
            The argument's name in error messages.
        n_inputs : int, optional
            The number of inputs the box must have.

        Returns
        -------
        InputBox or None
            ``value`` itself if it is an InputBox, a new one from a pair, None for None.

        Raises
        ------
        TypeError
            For anything else.
        ShapeError
            When ``n_inputs`` is given and the box has another number of inputs.
        """
        if value is None:
            return None
        if not isinstance(value, InputBox):
            if not isinstance(value, (tuple, list)) or len(value) != 2:
                raise TypeError(f"{name}: expected an InputBox or a pair (low, high), got {type(value).__name__}")
            value = cls(value[0], value[1])
        if n_inputs is not None and value.n_inputs != n_inputs:
            raise ShapeError(f"{name}: expected a box of {n_inputs} inputs, got {value!r}")
        return value

    @property
    def n_inputs(self) -> int:
        return self.low.shape[0]

    def _require_bounded(self, lo: np.ndarray, hi: np.ndarray, what: str, fix: str) -> None:
        bad = ~(np.isfinite(lo) & np.isfinite(hi))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValidationError(f"{what}: expected finite bounds, got dimension {i} unbounded (low={lo[i]}, high={hi[i]}); {fix}")

    def __repr__(self) -> str:
        return f"InputBox(low={self.low.tolist()}, high={self.high.tolist()})"

    def contains(self, u: np.ndarray, tol: float = 1e-12) -> np.ndarray:
        """Which rows of ``u`` lie in the box.

        Parameters
        ----------
        u : array_like of shape (n, n_inputs) or (n_inputs,)
        tol : float, default 1e-12
            How far outside a bound a value may lie and still count as inside.

        Returns
        -------
        ndarray of bool, shape (n,)
        """
        u = as_samples(u, "u", n_dim=self.n_inputs, allow_1d="point")
        return np.all((u >= self.low - tol) & (u <= self.high + tol), axis=1)

    def sample(self, n: int, rng: int | np.random.Generator | None = None) -> np.ndarray:
        """``n`` inputs drawn uniformly from the box (every bound must be finite).

        Parameters
        ----------
        n : int
            The number of inputs, ``n >= 0``.
        rng : int, numpy.random.Generator or None
            Seed or generator (``numpy.random.default_rng(rng)``).

        Returns
        -------
        ndarray of shape (n, n_inputs)
        """
        n = as_int(n, "n", description="a non-negative integer number of samples")
        self._require_bounded(self.low, self.high, "InputBox.sample", "sample from a bounded InputBox")
        return np.random.default_rng(rng).uniform(self.low, self.high, size=(n, self.n_inputs))

    def grid(self, counts: Sequence[int], low: Sequence[float] | None = None, high: Sequence[float] | None = None) -> "ActionSet":
        """A regular grid of actions over the box or a sub-box.

        Parameters
        ----------
        counts : sequence of int
            Points per dimension (one entry per input), bounds included.
        low, high : array_like of shape (n_inputs,), optional
            The bounds of the grid, finite; default the box's (which must then be finite).

        Returns
        -------
        ActionSet
            The ``prod(counts)`` grid points (the last input varying fastest), checked against this box.
        """
        lo = self.low if low is None else np.asarray(low, dtype=float)
        hi = self.high if high is None else np.asarray(high, dtype=float)
        if len(counts) != self.n_inputs:
            raise ShapeError(f"counts: expected {self.n_inputs} entries, got {len(counts)}")
        self._require_bounded(lo, hi, "InputBox.grid", "pass finite low= and high= to grid")
        axes = [np.linspace(lo[i], hi[i], int(c)) for i, c in enumerate(counts)]
        return ActionSet(np.array(list(itertools.product(*axes))), box=self)


class ActionSet:
    """A finite set of P actions, array of shape (P, n_inputs), optionally checked against a box.

    Parameters
    ----------
    actions : array_like of shape (P, n_inputs)
        At least one action, one per row.
    box : InputBox, optional
        Every action must lie in it; it is kept as ``box`` (the continuous controllers use it).
    """

    def __init__(self, actions: np.ndarray, *, box: InputBox | None = None) -> None:
        actions = as_samples(actions, "actions", n_dim=None if box is None else box.n_inputs)
        if actions.shape[0] == 0:
            raise ShapeError("actions: expected at least one action, got an empty set")
        if box is not None and not np.all(box.contains(actions)):
            bad = actions[~box.contains(actions)][0]
            raise ValidationError(f"actions: expected every action inside {box!r}, got {bad.tolist()}")
        self.actions, self.box = actions, box

    @property
    def n_actions(self) -> int:
        return self.actions.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.actions.shape[1]

    def __len__(self) -> int:
        return self.n_actions

    def __repr__(self) -> str:
        return f"ActionSet(n_actions={self.n_actions}, n_inputs={self.n_inputs})"
