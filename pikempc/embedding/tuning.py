"""What ``KernelEmbedding(regularization="loo")`` selects, and how: the estimator's entry to the selection.

:func:`resolve_length_scales` turns the estimator's options into one mode; :func:`select_hyperparameters`
runs the exhaustive grid search of :func:`~pikempc.select_by_loo` (``"fixed"``: lambda only;
``"shared"`` with a user ``length_scale_grid``: every pair; as before the automatic search, with
no widening and no warning) or the automatic one
(:func:`~pikempc.embedding.search.search_hyperparameters`), and warns with
:class:`~pikempc.SelectionAtGridEdgeWarning` when a value sits on an edge of its widest grid.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from ..base.errors import SelectionAtGridEdgeWarning, ValidationError
from ..base.validation import as_int, check_nonnegative, check_positive
from ..blocks.kernels import Kernel
from .search import DEFAULT_REGULARIZATION_GRID, search_hyperparameters
from .selection import Coordinate, HyperparameterSelection, LeaveOneOutResult, length_scale_coordinates, select_by_loo

__all__ = ["LENGTH_SCALE_MODES", "resolve_length_scales", "select_hyperparameters", "describe_selection", "check_kernel_dimensions", "feature_scale",
           "check_regularization", "with_shared_length_scale"]

LENGTH_SCALE_MODES = ("fixed", "shared", "separate", "per_dimension")


def resolve_length_scales(option: Any, length_scale_grid: Any, kernel_given: bool, regularization: Any) -> str:
    """The mode (one of ``LENGTH_SCALE_MODES``) of the estimator's ``length_scales`` option.

    None resolves to ``"shared"`` with a ``length_scale_grid``, else to ``"separate"`` when no
    kernel is given, else to ``"fixed"``.

    Raises
    ------
    ValidationError
        For an unknown option, a searched mode or a grid without ``regularization="loo"``, or a grid with ``"fixed"``.
    """
    loo = isinstance(regularization, str) and regularization == "loo"
    if length_scale_grid is not None and not loo:
        raise ValidationError(
            f"length_scale_grid: a grid is only searched with regularization='loo', got regularization={regularization!r} "
            "(the grid would be ignored): pass regularization='loo' to search it, or leave length_scale_grid=None"
        )
    if option is None:
        if length_scale_grid is not None:
            return "shared"
        return "fixed" if kernel_given else "separate"
    if not isinstance(option, str) or option not in LENGTH_SCALE_MODES:
        raise ValidationError(f"length_scales: expected None, 'fixed', 'shared', 'separate' or 'per_dimension', got {option!r}")
    if option != "fixed" and not (isinstance(regularization, str) and regularization == "loo"):
        raise ValidationError(
            f"length_scales: selecting length scales ({option!r}) needs regularization='loo', got regularization={regularization!r}"
        )
    if option == "fixed" and length_scale_grid is not None:
        raise ValidationError("length_scale_grid: expected None with length_scales='fixed' (nothing to search), got a grid")
    return option


def select_hyperparameters(
    joint: Kernel,
    Z: np.ndarray,
    targets: np.ndarray,
    *,
    mode: str,
    regularization_grid: Any,
    length_scale_grid: Any,
    subsample: Any,
    shared: Callable[[Kernel, float], Kernel],
    progress: Any = None,
) -> tuple[HyperparameterSelection | LeaveOneOutResult, Kernel]:
    """The leave-one-out selection for ``mode`` and the joint kernel with the selected length scales.

    Parameters
    ----------
    joint : Kernel
        The joint kernel on the scaled inputs ``Z`` (M, d).
    targets : ndarray of shape (M, n_outputs)
    mode : str
        From :func:`resolve_length_scales`.
    regularization_grid, length_scale_grid : array_like or None
        The user grids (validated here).
    subsample : int or None
        The estimator's ``selection_subsample``.
    shared : callable
        ``shared(joint, ell)``: the joint kernel with one length scale for both factors (raises
        when that would discard a separate input kernel or per-dimension length scales).
    progress : tqdm-like, optional
        Told about every evaluation of the automatic search (:func:`search_hyperparameters`).
    """
    lams = None if regularization_grid is None else check_positive(regularization_grid, "regularization_grid").ravel()
    ells = None if length_scale_grid is None else check_positive(length_scale_grid, "length_scale_grid").ravel()
    subsample = None if subsample is None else as_int(subsample, "selection_subsample", minimum=2)
    if mode == "fixed" or (mode == "shared" and ells is not None):
        # the exhaustive search, as before the automatic one: no widening, no warning
        lams = DEFAULT_REGULARIZATION_GRID if lams is None else lams
        if mode == "fixed":
            return select_by_loo(lambda _: joint.gram(Z), targets, [None], lams), joint
        shared(joint, float(ells[0]))  # its checks, before any Gram matrix
        result = select_by_loo(lambda ell: shared(joint, ell).gram(Z), targets, ells, lams)
        return result, shared(joint, result.length_scale)
    if mode == "shared":
        bounds = [c.bounds for c in length_scale_coordinates(shared(joint, 1.0), Z.shape[1])]
        coordinates = [Coordinate("length_scale", tuple(range(Z.shape[1])), None, bounds[0])] if bounds else []
    else:
        coordinates = length_scale_coordinates(joint, Z.shape[1], per_dimension=mode == "per_dimension")
    if not coordinates:
        raise TypeError(f"length_scales={mode!r}: searching length scales needs a kernel that declares a length_scale hyperparameter, got {joint!r}")
    result = search_hyperparameters(
        joint, Z, targets, coordinates=coordinates, length_scale_grid=ells, regularization_grid=lams, subsample=subsample, progress=progress
    )
    if result.at_edge:
        values = {"regularization": result.regularization, **{c.label: _value(result, c) for c in coordinates}}
        _warn_at_edge({name: values[name] for name in result.at_edge})
    return result, joint.with_hyperparameters(**result.hyperparameters)


def describe_selection(regularization: float, kernel: Kernel) -> str:
    """``"lambda=..., state length scale=..., input length scale=..."`` of a fitted embedding's kernel."""
    text = f"lambda={regularization:.3g}"
    scales = {h.name: h.value for h in kernel.hyperparameters if h.name.split("__")[-1] == "length_scale"}
    for label, name in (("state length scale", "first__length_scale"), ("input length scale", "second__length_scale")):
        value = scales.get(name, scales.get("length_scale") if label.startswith("state") else None)
        if value is not None:
            text += f", {label}={_format(value)}"
    return text


def _format(value: Any) -> str:
    value = np.asarray(value)
    return f"{float(value):.3g}" if value.ndim == 0 else "[" + ", ".join(f"{v:.3g}" for v in value) + "]"


def _value(result: HyperparameterSelection, coordinate: Coordinate) -> float:
    value = np.asarray(result.hyperparameters[coordinate.name])
    return float(value if coordinate.dim is None else value[coordinate.dim])


def _warn_at_edge(values: dict[str, float]) -> None:
    named = ", ".join(f"{name} = {value:.3g}" for name, value in values.items())
    warnings.warn(
        f"regularization='loo': the selected {named} sits on an edge of its widest automatic grid, so it bounds "
        "the optimum rather than attaining it (a length scale at the top: the leave-one-out error still falls as the "
        "kernel widens; lambda at the top: the data barely correct the prior). Give a wider grid "
        "(length_scale_grid, regularization_grid) or fix the value.",
        SelectionAtGridEdgeWarning,
        stacklevel=5,
    )


def check_kernel_dimensions(kernels: tuple[Kernel, Kernel], n_states: int, n_inputs: int) -> None:
    """Raise ValidationError when a per-dimension hyperparameter does not match its kernel's dimensions."""
    roles = [("kernel", kernels[0], n_states, "states (columns of X)")]
    if n_inputs:
        roles.append(("input_kernel", kernels[1], n_inputs, "inputs (columns of U)"))
    for name, kernel, d, what in roles:
        for h in kernel.hyperparameters:
            value = np.asarray(h.value)
            if "__" not in h.name and value.ndim == 1 and value.shape[0] != d:
                default = " (input_kernel defaults to kernel; pass input_kernel= explicitly)" if name == "input_kernel" and kernels[0] is kernels[1] else ""
                raise ValidationError(
                    f"{name}: {kernel!r} has {value.shape[0]} per-dimension {h.name} entries, but it acts on the "
                    f"{d} {what}{default}: give {d} entries or a scalar"
                )


def feature_scale(Z: np.ndarray) -> np.ndarray:
    """Per-column standard deviation of ``Z`` (1 where it is 0): the scaling of ``standardize=True``."""
    # the standard deviation of Z / max|Z|, scaled back: no overflow for inputs of any magnitude
    peak = np.max(np.abs(Z), axis=0, initial=0.0)
    peak = np.where(peak > 0, peak, 1.0)
    scale = peak * (Z / peak).std(axis=0) if Z.shape[0] > 1 else np.ones(Z.shape[1])
    return np.where(scale > 0, scale, 1.0)


def check_regularization(regularization: Any) -> float | str:
    """The estimator's ``regularization``: a number >= 0 or ``"loo"``, else a ValidationError."""
    if isinstance(regularization, str):
        if regularization != "loo":
            raise ValidationError(f"regularization: expected a number >= 0 or 'loo', got {regularization!r}")
        return "loo"
    return check_nonnegative(regularization, "regularization")


def with_shared_length_scale(joint: Kernel, ell: float, separate_input_kernel: bool) -> Kernel:
    """The joint kernel with its declared ``length_scale`` hyperparameter(s) set to ``ell`` (a shared grid point)."""
    scales = [h for h in joint.hyperparameters if h.name.split("__")[-1] == "length_scale"]
    if not scales:
        raise TypeError(f"length_scale_grid: searching length scales needs a kernel that declares a length_scale hyperparameter, got {joint!r}")
    if separate_input_kernel or any(np.ndim(h.value) for h in scales):
        raise ValidationError(
            "length_scale_grid: a searched length scale replaces the scalar length scale shared by the state "
            "and input kernels; got a separate input_kernel or per-dimension length scales, which the search "
            "would discard (use standardize=True for per-dimension scaling, or leave length_scale_grid=None)"
        )
    return joint.with_hyperparameters(length_scale=ell)
