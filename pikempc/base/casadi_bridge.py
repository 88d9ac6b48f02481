"""The single place where numpy and CasADi values are converted."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from .errors import ShapeError

__all__ = ["to_dm", "to_numpy", "as_casadi_column", "call_on_symbols", "column_function", "BatchFunction"]

# casadi >= 3.8 warns until a NumPy interoperability mode is chosen; we want the
# casadi-aware mode (numpy ufuncs on CasADi objects stay symbolic).
if hasattr(ca.GlobalOptions, "setNumpyMode"):
    ca.GlobalOptions.setNumpyMode(1)


def to_dm(samples: np.ndarray) -> ca.DM:
    """Convert an array of shape (n_samples, n_dim) to a DM of shape (n_dim, n_samples)."""
    return ca.DM(np.ascontiguousarray(np.asarray(samples, dtype=np.float64).T))


def to_numpy(value: Any) -> np.ndarray:
    """Convert a CasADi DM (columns are samples) to a float64 array with samples as rows."""
    if isinstance(value, ca.DM):
        return np.asarray(value.full(), dtype=np.float64).T
    return np.asarray(value, dtype=np.float64).T


def call_on_symbols(fn: Any, *args: Any, what: str) -> Any:
    """``fn(*args)`` on CasADi symbols; a Python branch on a symbol becomes a TypeError naming ``casadi.if_else``."""
    try:
        return fn(*args)
    except RuntimeError as exc:
        if "truth value" not in str(exc):
            raise
        raise TypeError(
            f"{what}: it branches on a symbolic value (e.g. `if x[0] > 0:`, or and/or/not on a comparison); "
            "it is called once on CasADi symbols, so write the branch as "
            "casadi.if_else(condition, value_if_true, value_if_false) (or casadi.fmax / casadi.fmin). "
            f"CasADi said: {exc}"
        ) from exc


def as_casadi_column(expr: Any, n: int, what: str) -> Any:
    """A CasADi expression (or a list of them) as a column of ``n`` entries, or a clear error."""
    if isinstance(expr, (list, tuple)):
        expr = ca.vertcat(*expr)
    if not isinstance(expr, (ca.SX, ca.MX, ca.DM)):
        try:
            expr = ca.SX(expr)
        except (NotImplementedError, TypeError, RuntimeError):
            raise TypeError(f"{what}: expected a CasADi expression, got {type(expr).__name__}") from None
    if expr.numel() != n:
        raise ShapeError(f"{what}: expected an expression with {n} entries (one per state), got shape {expr.shape}")
    return ca.reshape(expr, n, 1)


def column_function(fn: Any, n: int, name: str) -> ca.Function:
    """``fn`` called once on an SX column of ``n`` entries, as a Function (y) -> non-empty column."""
    y = ca.SX.sym("y", n)
    try:
        value = fn(y)
    except (TypeError, IndexError, RuntimeError) as exc:
        raise TypeError(f"{name}: expected a callable on a CasADi column of {n} entries, calling it failed: {exc}") from None
    value = value if isinstance(value, ca.SX) else ca.SX(value)
    if value.numel() == 0 or value.size2() != 1:
        raise ShapeError(f"{name}: expected a non-empty column expression, got shape {value.shape}")
    return ca.Function(name, [y], [value], ["y"], ["value"])


class BatchFunction:
    """A ``casadi.Function`` evaluated on numpy batches (samples as rows), mapped once per batch size.

    ``batch(A, B, ...)`` with arrays of shape (n, dim_k) (or (1, dim_k), the same value for
    every row) returns the first output for every row, shape (n, n_out).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._maps: dict[int, ca.Function] = {}

    def mapped(self, n: int) -> ca.Function:
        """The Function mapped over ``n`` columns (built once per ``n``)."""
        if n not in self._maps:
            self._maps[n] = self.function.map(n)
        return self._maps[n]

    def __call__(self, *arrays: np.ndarray) -> np.ndarray:
        n = arrays[0].shape[0]
        if n == 0:
            return np.zeros((0, self.function.numel_out(0)))
        args = [to_dm(a) for a in arrays]
        return to_numpy(self.mapped(n)(*args))


class BufferedFunction:
    """A ``casadi.Function`` of dense vector inputs evaluated into preallocated numpy buffers.

    ``buffered(a, b, ...)`` copies the inputs (array_like of each input's size) into the
    Function's argument buffers, evaluates it and returns a copy of its first output, flat in
    CasADi's column-major order (:meth:`all_outputs`: of every output); a failed evaluation (a
    nonzero return, e.g. a compiled QP that fails) raises ``RuntimeError``. This skips the DM
    conversions of an ordinary call (measured on a 3 x 210 output: 19 us against 66 us; for the
    compiled MPC step's seven inputs and three outputs 0.02 ms against 0.2 ms): the hot paths of
    the per-step model calls.
    Pickles as its Function (the buffers are rebuilt). Not thread-safe: the buffers are shared
    (studies run one thread per worker process).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._setup()

    def _setup(self) -> None:
        f = self.function
        self._buffer, self._trigger = f.buffer()
        self._args = [np.zeros(f.numel_in(i)) for i in range(f.n_in())]
        self._outs = [np.zeros(f.numel_out(i)) for i in range(f.n_out())]
        self._out = self._outs[0]
        for i, arg in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(arg))
        for i, out in enumerate(self._outs):
            self._buffer.set_res(i, memoryview(out))

    def __getstate__(self) -> dict[str, Any]:
        return {"function": self.function}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.function = state["function"]
        self._setup()

    def __call__(self, *args: Any) -> np.ndarray:
        self._evaluate(args)
        return self._out.copy()

    def all_outputs(self, *args: Any) -> tuple[np.ndarray, ...]:
        """Like calling it, but a copy of every output (flat, column-major), in order."""
        self._evaluate(args)
        return tuple(out.copy() for out in self._outs)

    def _evaluate(self, args: tuple[Any, ...]) -> None:
        for buffer, value in zip(self._args, args):
            buffer[:] = np.ravel(value)
        self._trigger()
        if self._buffer.ret() != 0:
            raise RuntimeError(f"{self.function.name()}: evaluation failed")
