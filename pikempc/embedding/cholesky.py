"""A lower Cholesky factor that grows in place: append samples, forget the oldest ones, solve.

:class:`CholeskyFactor` starts from LAPACK's factor of a fit (solved by ``cho_solve``). The first
append copies it once into a row-major buffer with spare capacity; later appends write only the
new rows (O(M^2 n) for n samples, no copy of the factor), and solves read the buffer in place
(:func:`~pikempc.embedding.triangular.solve_lower_rows`, BLAS with a leading dimension). Forgetting the oldest k samples is k rank-one updates of the trailing block (O(k M^2)),
into a new buffer. A factor never changes the rows another factor object sees: appending from a
factor that is not the newest of its buffer copies the buffer first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from .triangular import solve_lower_rows

__all__ = ["CholeskyFactor"]

_GROWTH = 1.5


class _Buffer:
    """A (cap, cap) row-major array and how many of its rows are written."""

    def __init__(self, capacity: int) -> None:
        self.array = np.zeros((capacity, capacity))
        self.rows = 0


class CholeskyFactor:
    """``L`` with ``L L^T = A`` (lower), for solves with A and appends of rows and columns to A."""

    def __init__(self, lapack: tuple[np.ndarray, bool] | None = None, buffer: _Buffer | None = None, size: int = 0) -> None:
        self._lapack, self._buffer = lapack, buffer
        self.size = int(lapack[0].shape[0]) if lapack is not None else int(size)

    @classmethod
    def from_lapack(cls, factor: tuple[np.ndarray, bool]) -> "CholeskyFactor":
        """Wrap ``scipy.linalg.cho_factor(A, lower=True)``'s result (its upper triangle is ignored)."""
        return cls(lapack=factor)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The factor as metadata and arrays (:mod:`pikempc.embedding.persistence`), kept as it is stored.

        LAPACK's array (its solves go through ``cho_solve``), or the buffer's written block and
        capacity (solves in place on the buffer): a loaded factor solves bit-identically.
        """
        if self._lapack is not None:
            return {"storage": "lapack"}, {"lower": self._lapack[0]}
        return {"storage": "buffer", "capacity": int(self._buffer.array.shape[0])}, {"lower": np.ascontiguousarray(self.lower())}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> "CholeskyFactor":
        """The factor :meth:`to_arrays` gave."""
        lower = arrays["lower"]
        if lower.ndim != 2 or lower.shape[0] != lower.shape[1]:
            raise ValueError(f"a Cholesky factor must be square, got shape {lower.shape}")
        if meta["storage"] == "lapack":
            return cls.from_lapack((lower, True))
        size = lower.shape[0]
        buffer = _Buffer(max(int(meta["capacity"]), size))
        buffer.array[:size, :size] = lower
        buffer.rows = size
        return cls(buffer=buffer, size=size)

    def lower(self) -> np.ndarray:
        """The factor ``L`` (size, size): a view of the buffer, or LAPACK's array (upper triangle unspecified)."""
        if self._lapack is not None:
            return self._lapack[0]
        return self._buffer.array[: self.size, : self.size]

    def solve(self, values: np.ndarray) -> np.ndarray:
        """``A^{-1} values`` for values (size,) or (size, k)."""
        if self._lapack is not None:
            return scipy.linalg.cho_solve(self._lapack, values, check_finite=False)
        x = solve_lower_rows(self._buffer.array, self.size, np.array(values, dtype=np.float64, order="C"))
        return solve_lower_rows(self._buffer.array, self.size, x, transpose=True)

    def solve_transposed(self, values: np.ndarray) -> np.ndarray:
        """``L^{-T} values`` for values (size,) or (size, k)."""
        if self._lapack is not None:
            return scipy.linalg.solve_triangular(self._lapack[0], values, lower=True, trans="T", check_finite=False)
        return solve_lower_rows(self._buffer.array, self.size, np.array(values, dtype=np.float64, order="C"), transpose=True)

    def _writable(self, n: int) -> _Buffer:
        """A buffer holding this factor in its first ``size`` rows with room for ``n`` more, owned by the result."""
        buffer = self._buffer
        if buffer is not None and buffer.rows == self.size and buffer.array.shape[0] >= self.size + n:
            return buffer
        capacity = max(int(_GROWTH * (self.size + n)), self.size + n, 8)
        fresh = _Buffer(capacity)
        fresh.array[: self.size, : self.size] = self.lower()  # the upper triangle is never read
        fresh.rows = self.size
        return fresh

    def appended(self, cross: np.ndarray, corner: np.ndarray) -> "CholeskyFactor":
        """The factor of ``[[A, C], [C^T, D]]`` for ``C`` (size, n) and ``D`` (n, n).

        ``L21 = (L^{-1} C)^T``, ``L22 = chol(D - L21 L21^T)``. Raises
        ``numpy.linalg.LinAlgError`` (and changes nothing) when that is not positive definite.
        """
        m, n = cross.shape
        lower_left = self._forward(cross).T if m else np.zeros((n, 0))
        corner_factor = np.linalg.cholesky(corner - lower_left @ lower_left.T)
        buffer = self._writable(n)
        buffer.array[m : m + n, :m] = lower_left
        buffer.array[m : m + n, m : m + n] = corner_factor
        buffer.rows = m + n
        return CholeskyFactor(buffer=buffer, size=m + n)

    def _forward(self, B: np.ndarray) -> np.ndarray:
        """``L^{-1} B`` for B (size, k)."""
        if self._lapack is not None:
            return scipy.linalg.solve_triangular(self._lapack[0], B, lower=True, check_finite=False)
        return solve_lower_rows(self._buffer.array, self.size, np.array(B, dtype=np.float64, order="C"))

    def without_leading(self, k: int) -> "CholeskyFactor":
        """The factor of ``A[k:, k:]``: ``L22 L22^T + L21 L21^T`` by k rank-one updates, O(k M^2), in a new buffer."""
        L = self.lower()
        m = self.size - k
        buffer = _Buffer(max(int(_GROWTH * m), m, 8))
        block = buffer.array[:m, :m]
        block[...] = L[k:, k:]  # the upper triangle is never read
        for column in np.asarray(L[k:, :k]).T:
            _rank_one_update(block, column.copy())
        buffer.rows = m
        return CholeskyFactor(buffer=buffer, size=m)


def _rank_one_update(L: np.ndarray, x: np.ndarray) -> None:
    """In place: ``L`` becomes the factor of ``L L^T + x x^T``."""
    for j in range(L.shape[0]):
        r = np.hypot(L[j, j], x[j])
        c, s = r / L[j, j], x[j] / L[j, j]
        L[j, j] = r
        if j + 1 < L.shape[0]:
            L[j + 1 :, j] = (L[j + 1 :, j] + s * x[j + 1 :]) / c
            x[j + 1 :] = c * x[j + 1 :] - s * L[j + 1 :, j]
