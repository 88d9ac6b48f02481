"""The single place where numpy and CasADi values are converted."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["to_dm", "to_numpy", "column", "rows_to_columns"]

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


def column(value: Any, n: int) -> ca.DM:
    """Return a numeric vector as a DM column of length ``n``."""
    return ca.DM(np.asarray(value, dtype=np.float64).reshape(n, 1))


def rows_to_columns(x: np.ndarray) -> np.ndarray:
    """Transpose a samples-as-rows array to a contiguous samples-as-columns array."""
    return np.ascontiguousarray(x.T)
