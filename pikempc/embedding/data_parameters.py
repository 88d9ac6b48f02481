"""An embedding's data as NLP parameters with spare capacity: an update refills them, the NLP stays.

The NLP controllers (:class:`~pikempc.MPCController`, :class:`~pikempc.ContinuousController`)
build their expressions on parameter symbols of the named arrays of
:meth:`KernelEmbedding.symbolic_arrays` and :meth:`EmbeddedCost.symbolic_arrays` instead of
constants. After :meth:`KernelEmbedding.update` they pass the new arrays as parameter values
(:meth:`DataParameters.values`, O(size)) and keep their NLP, solvers and compiled code.

Each labelled axis (``"features"``: samples or landmarks; ``"support"``: the fallback's
landmarks) has a capacity, and the arrays are zero padded up to it (a zero feature row
contributes nothing: its coefficients and weights are zero). The capacity is the axis's bound
where the embedding has one (:func:`capacity_bounds`: ``rank``, ``max_samples``, the ``"auto"``
fallback's :data:`~pikempc.embedding.fallback.AUTO_MAX_RANK` landmarks), else the current size;
when new data outgrow it, or change the structure (e.g. the fallback appears), ``values``
returns None and the owner rebuilds with :func:`grown` capacities (:data:`GROWTH` times the size
plus :data:`HEADROOM`), so that an exact embedding growing one sample per step rebuilds
O(log M) times.
"""

from __future__ import annotations

from functools import cached_property

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ..base.symbolic_arrays import SymbolicArrays
from .fallback import AUTO_MAX_RANK

if TYPE_CHECKING:  # pragma: no cover
    from .estimator import KernelEmbedding

__all__ = ["DataParameters", "ParameterColumn", "StepParameters", "capacity_bounds", "grown", "GROWTH", "HEADROOM"]

#: A rebuilt axis has room for this many times its size (plus :data:`HEADROOM`).
GROWTH = 1.25
#: Extra room of a rebuilt axis, so that small embeddings do not rebuild at every update.
HEADROOM = 16


def axis_sizes(arrays: SymbolicArrays) -> dict[str, int]:
    """The size of each labelled axis, checked to agree across the arrays."""
    sizes: dict[str, int] = {}
    for name, a in arrays.items():
        for label, n in ((a.rows, a.value.shape[0]), (a.cols, a.value.shape[1])):
            if label is not None and sizes.setdefault(label, n) != n:
                raise ValueError(f"symbolic arrays: axis {label!r} has {sizes[label]} entries elsewhere, {n} in {name!r}")
    return sizes


def capacity_bounds(embedding: "KernelEmbedding") -> dict[str, int]:
    """The largest size each labelled axis can reach by updates of ``embedding``, where it is bounded."""
    bounds: dict[str, int] = {}
    limits = [n for n in (embedding.rank, embedding.max_samples) if n is not None]
    if limits:
        bounds["features"] = int(min(limits))
    if embedding.fallback == "auto":
        bounds["support"] = AUTO_MAX_RANK
    return bounds


def grown(arrays: SymbolicArrays, bounds: Mapping[str, int], previous: Mapping[str, int] | None = None) -> dict[str, int]:
    """Capacities for a (re)build: an axis's bound where it has one, else its size on a first build
    (``previous`` None) and :data:`GROWTH` times it plus :data:`HEADROOM` on a rebuild."""
    out = {}
    for label, n in axis_sizes(arrays).items():
        if label in bounds:
            out[label] = max(n, int(bounds[label]))
        else:
            out[label] = n if previous is None else max(n, math.ceil(GROWTH * n) + HEADROOM, previous.get(label, 0))
    return out


class DataParameters:
    """Parameter symbols of named arrays, each labelled axis of ``capacity`` entries.

    Parameters
    ----------
    arrays : dict of str to SymbolicArray
        The arrays at build time (their names, fixed sizes and labels make the structure).
    sym : callable
        ``casadi.SX.sym`` or ``casadi.MX.sym``.
    capacity : mapping of str to int, optional
        Entries per labelled axis (at least the current size; default the current size).

    Attributes
    ----------
    symbols : dict of str to casadi.SX or casadi.MX
        One matrix symbol per array, padded to the capacity, for the ``arrays`` argument of the
        symbolic forms.
    vector : casadi.SX or casadi.MX
        Every symbol's entries (column-major) in one column, to append to the NLP's parameters.
    size : int
    capacity : dict of str to int
    """

    def __init__(self, arrays: SymbolicArrays, sym: Callable[..., Any], capacity: Mapping[str, int] | None = None) -> None:
        sizes = axis_sizes(arrays)
        self.capacity = {label: max(n, int((capacity or {}).get(label, 0))) for label, n in sizes.items()}
        self._layout = {name: (a.rows, a.cols, a.value.shape) for name, a in arrays.items()}
        self.symbols = {name: sym(name, *self._shape(name)) for name in arrays}
        self.vector = ca.vertcat(*(ca.vec(s) for s in self.symbols.values())) if self.symbols else sym("data", 0, 1)
        self.size = int(self.vector.numel())

    @classmethod
    def for_embedding(cls, arrays: SymbolicArrays, sym: Callable[..., Any], embedding: "KernelEmbedding", previous: "DataParameters | None" = None) -> "DataParameters":
        """The parameters of ``arrays`` (of ``embedding``'s data) with :func:`grown` capacities: a first
        build, or a rebuild after data outgrew ``previous``."""
        return cls(arrays, sym, grown(arrays, capacity_bounds(embedding), None if previous is None else previous.capacity))

    def padded(self, values: np.ndarray | None, label: str) -> np.ndarray:
        """``values`` (one per entry of axis ``label``; None: none) with zeros up to its capacity."""
        out = np.zeros(self.capacity.get(label, 0))
        if values is not None:
            out[: values.shape[0]] = values
        return out

    def _shape(self, name: str) -> tuple[int, int]:
        rows, cols, shape = self._layout[name]
        return (shape[0] if rows is None else self.capacity[rows], shape[1] if cols is None else self.capacity[cols])

    def fits(self, arrays: SymbolicArrays) -> bool:
        """True when ``arrays`` have the build's structure (names, labels, fixed sizes) and fit the capacity."""
        if list(arrays) != list(self._layout):
            return False
        for name, a in arrays.items():
            rows, cols, shape = self._layout[name]
            if (a.rows, a.cols) != (rows, cols):
                return False
            for label, n, fixed in ((rows, a.value.shape[0], shape[0]), (cols, a.value.shape[1], shape[1])):
                if (label is None and n != fixed) or (label is not None and n > self.capacity[label]):
                    return False
        return True

    def values(self, arrays: SymbolicArrays) -> np.ndarray | None:
        """The parameter values of ``arrays`` (zero padded, in :attr:`vector`'s order), or None unless they :meth:`fits`."""
        if not self.fits(arrays):
            return None
        parts = []
        for name, a in arrays.items():
            padded = np.zeros(self._shape(name))
            padded[: a.value.shape[0], : a.value.shape[1]] = a.value
            parts.append(padded.ravel(order="F"))
        return np.concatenate(parts) if parts else np.zeros(0)


class ParameterColumn:
    """An NLP's parameter column: ``n_head`` per-step entries, then the data's :attr:`values`.

    The column's CasADi form is built once per data, not per step: measured, converting a NumPy
    array of 6000 entries to CasADi takes 0.3 ms, copying a CasADi column of it 0.01 ms.
    """

    def __init__(self, n_head: int, values: np.ndarray) -> None:
        self.n_head, self.values = int(n_head), values
        self._template = ca.DM(np.concatenate([np.zeros(self.n_head), values]))

    def __call__(self, head: np.ndarray) -> ca.DM:
        """The column with the per-step entries ``head`` (n_head,) ahead of the data's values."""
        return self.step(head).dm

    def step(self, head: np.ndarray) -> "StepParameters":
        """The column with the per-step entries ``head`` (n_head,), built in the form asked of it."""
        return StepParameters(self, np.array(head, dtype=np.float64).ravel())

    def dm(self, head: np.ndarray) -> ca.DM:
        """The CasADi column with the per-step entries ``head``: a copy of the template, its head set."""
        p = ca.DM(self._template)
        if self.n_head:
            p[: self.n_head] = head
        return p


class StepParameters:
    """One step's parameter column (:class:`ParameterColumn`), as NumPy (:attr:`array`, ``np.asarray``: the
    head and the data's values, a few microseconds) or CasADi (:attr:`dm`, 50 us for 6000 entries), each
    built on first use, so that a compiled controller that reads NumPy never builds the CasADi form."""

    def __init__(self, column: ParameterColumn, head: np.ndarray) -> None:
        self._column, self.head = column, head

    @cached_property
    def dm(self) -> ca.DM:
        """The column as a CasADi column."""
        return self._column.dm(self.head)

    @cached_property
    def array(self) -> np.ndarray:
        """The column as a flat NumPy array (built once: a step reads it for its solve and its cost)."""
        return np.concatenate([self.head, self._column.values])

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return self.array if dtype is None else self.array.astype(dtype)

    def __len__(self) -> int:
        return self.head.size + self._column.values.size
