"""Input validation: canonical float64 arrays of shape (n_samples, n_dim), or a clear error."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import NonFiniteError, ShapeError, ValidationError

#: What every ``rng`` argument accepts (passed to ``numpy.random.default_rng``).
Rng = int | np.random.Generator | None

__all__ = [
    "Rng",
    "as_samples",
    "as_number",
    "as_int",
    "as_probability",
    "as_point",
    "check_positive",
    "check_nonnegative",
    "check_kwargs_empty",
    "input_sequence",
    "cost_values",
]


def as_samples(
    value: Any,
    name: str,
    n_dim: int | None = None,
    n_samples: int | None = None,
    allow_1d: str = "rows",
) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (n_samples, n_dim).

    Parameters
    ----------
    value : array_like
        Samples as rows. A 1-D array is read as one sample when ``allow_1d == "point"``
        (or when its length equals ``n_dim``), and otherwise as one sample per entry; with
        ``n_dim == 1`` it is always one sample per entry.
    name : str
        Argument name used in error messages.
    n_dim, n_samples : int, optional
        Required number of columns / rows.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name}: expected a numeric array, got {type(value).__name__} ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        # with one required column a 1-D array can only be a batch of scalar samples
        if n_dim != 1 and (allow_1d == "point" or (n_dim is not None and n_dim == arr.shape[0])):
            arr = arr.reshape(1, -1)
        else:
            arr = arr.reshape(-1, 1)
    elif arr.ndim != 2:
        raise ShapeError(f"{name}: expected a 2-D array of shape (n_samples, n_dim), got {arr.ndim}-D shape {arr.shape}")
    if n_dim is not None and arr.shape[1] != n_dim:
        raise ShapeError(f"{name}: expected {n_dim} columns, got shape {arr.shape}")
    if n_samples is not None and arr.shape[0] != n_samples:
        raise ShapeError(f"{name}: expected {n_samples} rows (one per sample), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteError(f"{name}: expected finite values, got {arr[tuple(bad)]} at row {bad[0]}, column {bad[1]}")
    return arr


def as_point(value: Any, name: str, n_dim: int) -> np.ndarray:
    """Return one point as a finite float64 vector of shape (n_dim,)."""
    arr = as_samples(value, name, n_dim=n_dim, n_samples=1, allow_1d="point")
    return arr[0]


def check_positive(value: Any, name: str) -> np.ndarray:
    """Return ``value`` as a float array, raising unless every entry is finite and > 0."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValidationError(f"{name}: expected positive finite values, got {value!r}")
    return arr


def as_number(value: Any, name: str, expected: str, valid: Callable[[float], bool] = np.isfinite) -> float:
    """``value`` as a float for which ``valid`` holds, else ValidationError "name: expected <expected>, got <value>".

    Strings are not numbers here (``float("1")`` would accept them).
    """
    try:
        if isinstance(value, (str, bytes)):
            raise TypeError
        out = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{name}: expected {expected}, got {value!r}") from None
    if not valid(out):
        raise ValidationError(f"{name}: expected {expected}, got {value!r}")
    return out


def as_int(value: Any, name: str, minimum: int | None = 0, maximum: int | None = None, description: str | None = None) -> int:
    """``value`` as a Python int in [minimum, maximum], else a ValidationError naming ``name``.

    Python and NumPy integers and integral floats (``2.0``) are integers here; bools, strings
    and non-integral numbers are not. ``None`` as a bound leaves that side open. ``description``
    replaces the description of the bounds in the message (e.g. "an integer H >= 1").
    """
    bounds = [f"{op} {bound}" for op, bound in ((">=", minimum), ("<=", maximum)) if bound is not None]
    expected = "an integer " + " and ".join(bounds) if bounds else "an integer"
    if maximum is None and minimum in (0, 1):
        expected = "a non-negative integer" if minimum == 0 else "a positive integer"
    expected = expected if description is None else description
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        out = int(value)
    elif isinstance(value, (float, np.floating)) and float(value).is_integer():
        out = int(value)
    else:
        raise ValidationError(f"{name}: expected {expected}, got {value!r}")
    if (minimum is not None and out < minimum) or (maximum is not None and out > maximum):
        raise ValidationError(f"{name}: expected {expected}, got {value!r}")
    return out


def as_probability(value: Any, name: str) -> float:
    """``value`` as a float in [0, 1], or a ValidationError."""
    return as_number(value, name, "a probability in [0, 1]", lambda p: 0.0 <= p <= 1.0)


def check_nonnegative(value: Any, name: str) -> float:
    """Return ``value`` as a float, raising unless it is finite and >= 0."""
    return as_number(value, name, "a non-negative finite number", lambda v: bool(np.isfinite(v)) and v >= 0)


def check_kwargs_empty(kwargs: dict, where: str) -> None:
    """Raise ``TypeError`` naming any unexpected keyword arguments."""
    if kwargs:
        names = ", ".join(sorted(kwargs))
        raise TypeError(f"{where} got unexpected keyword argument(s): {names}")


def input_sequence(inputs: Any, n: int, n_inputs: int, n_steps: int | None) -> list[np.ndarray | None]:
    """Per-step inputs for ``n`` trajectories: a list of arrays (n, n_inputs), or of None when autonomous.

    ``inputs`` has shape (n_steps, n_inputs) (shared) or (n, n_steps, n_inputs); without inputs
    ``n_steps`` gives the length.
    """
    if inputs is None:
        if n_steps is None or int(n_steps) < 0:
            raise ValidationError(f"n_steps: expected a non-negative integer when no inputs are given, got {n_steps!r}")
        if n_inputs:
            raise ShapeError(f"inputs: expected an array of {n_inputs} inputs per step, got None")
        return [None] * int(n_steps)
    arr = np.asarray(inputs, dtype=np.float64)
    if arr.ndim == 2:
        arr = np.broadcast_to(arr[None], (n,) + arr.shape)
    if arr.ndim != 3 or arr.shape[0] != n or arr.shape[2] != n_inputs:
        raise ShapeError(f"inputs: expected shape (n_steps, {n_inputs}) or ({n}, n_steps, {n_inputs}), got {np.shape(inputs)}")
    if n_steps is not None and arr.shape[1] != n_steps:
        raise ShapeError(f"inputs: expected {n_steps} steps, got {arr.shape[1]}")
    return [arr[:, k] for k in range(arr.shape[1])]


def cost_values(values: Any, n: int, name: str = "cost") -> np.ndarray:
    """A cost's output checked to hold one finite value per row: array of shape (n,)."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape not in ((n,), (n, 1)):
        raise ShapeError(
            f"{name}: expected one value per row of Y, shape ({n},), got shape {values.shape}; "
            "make the cost vectorised over rows, e.g. lambda Y: np.sum(Y**2, axis=1)"
        )
    values = values.reshape(n)
    if not np.all(np.isfinite(values)):
        raise NonFiniteError(f"{name}: expected finite values, got NaN or inf")
    return values
