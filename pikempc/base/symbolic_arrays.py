"""Named numeric arrays that a symbolic expression is built from, as constants or as NLP parameters.

A kernel, a representation or an embedded cost that supports it splits its symbolic form into
named 2-D arrays (:class:`SymbolicArray`: samples, coefficients, weights) and an expression of
CasADi forms of them. The forms are either the arrays themselves as constants
(:func:`as_constants`) or parameter symbols of an NLP (:class:`pikempc.embedding.data_parameters.DataParameters`),
so that new data change the parameter values and not the NLP. An axis that grows with the data
(one row per sample or landmark) is labelled; a zero row or column on a labelled axis must
contribute nothing (or a finite term that a zero elsewhere cancels), so that arrays can be padded.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["SymbolicArray", "SymbolicArrays", "as_constants", "relabelled", "subset"]


@dataclasses.dataclass(frozen=True)
class SymbolicArray:
    """A 2-D array of a symbolic expression, with the growing dimension each axis follows (None: fixed)."""

    value: np.ndarray
    rows: str | None = None
    cols: str | None = None

    def __post_init__(self) -> None:
        value = np.asarray(self.value, dtype=np.float64)
        object.__setattr__(self, "value", value.reshape(-1, 1) if value.ndim == 1 else value)
        if self.value.ndim != 2:
            raise ValueError(f"SymbolicArray: expected a 1-D or 2-D array, got shape {np.shape(self.value)}")


#: An expression's arrays by name, in a fixed order.
SymbolicArrays = dict[str, SymbolicArray]


def as_constants(arrays: Mapping[str, SymbolicArray]) -> dict[str, ca.DM]:
    """Every array as a CasADi constant."""
    return {name: ca.DM(a.value) for name, a in arrays.items()}


def relabelled(prefix: str, arrays: Mapping[str, SymbolicArray], dims: Mapping[str, str]) -> SymbolicArrays:
    """``arrays`` with their names prefixed by ``prefix + "."`` and their axis labels renamed by ``dims``."""
    def dim(label: str | None) -> str | None:
        return None if label is None else dims.get(label, label)

    return {f"{prefix}.{name}": SymbolicArray(a.value, dim(a.rows), dim(a.cols)) for name, a in arrays.items()}


def subset(prefix: str, entries: Mapping[str, Any], separator: str = ".") -> dict[str, Any]:
    """The entries named ``prefix + separator + <name>``, by ``<name>`` (the inverse of :func:`relabelled`'s naming)."""
    head = prefix + separator
    return {name[len(head):]: value for name, value in entries.items() if name.startswith(head)}
