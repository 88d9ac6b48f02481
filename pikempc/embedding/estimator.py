"""The kernel embedding estimator: data-driven without a prior, physics-informed with one."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ..base.errors import ValidationError
from ..base.params import Parameters
from ..base.validation import as_samples, check_kwargs_empty
from ..blocks.kernels import GaussianKernel, Kernel, ProductKernel
from .build import build_representation, check_rank, is_low_rank
from .fallback import check_fallback
from .online import check_max_samples, window
from .online import update as online_update
from .persistence import Persistent
from .prior import as_prior
from .queries import EmbeddingQueries
from .search import SUBSAMPLE
from .selection import HyperparameterSelection, LeaveOneOutResult
from .symbolic import SymbolicForms
from .tuning import (
    check_kernel_dimensions, check_regularization, describe_selection, feature_scale, resolve_length_scales, select_hyperparameters,
    with_shared_length_scale,
)

__all__ = ["KernelEmbedding"]

#: How a cost is embedded (see ``KernelEmbedding(form=...)``).
FORMS = ("paper", "residual")


class KernelEmbedding(Parameters, EmbeddingQueries, SymbolicForms, Persistent):
    r"""Conditional kernel embedding of a transition kernel, optionally biased by a prior model.

    With samples :math:`(x_i, u_i, y_i)`, prior :math:`\tilde f`, Gram matrix
    :math:`G_{ij} = k(x_i, x_j)\, l(u_i, u_j)`, :math:`W = (G + \lambda I)^{-1}` (lambda
    **unscaled**: not multiplied by the number of samples) and feature vector
    :math:`K(x, u)_i = k(x_i, x)\, l(u_i, u)`, the expected cost of the next state is

    .. math:: \mathbb E[c(y) \mid x, u] \approx (\mathbf c - \tilde{\mathbf c})^\top W K(x, u) + c(\tilde f(x, u))

    with :math:`\mathbf c_i = c(y_i)` and :math:`\tilde{\mathbf c}_i = c(\tilde f(x_i, u_i))`.
    Without a prior both prior terms vanish (the data-driven embedding).

    Parameters
    ----------
    prior : DiscreteModel, casadi.Function, callable or None
        The approximate model ``f~(x, u)``. A callable is called on numpy batches
        ``prior(X, U) -> (n, n_outputs)`` (U has 0 columns for autonomous systems); only a
        DiscreteModel or a casadi.Function also gives the symbolic forms.
    kernel : Kernel, default GaussianKernel(1.0)
        Kernel k on the states (or inputs of the regression).
    input_kernel : Kernel, optional
        Kernel l on the control inputs; defaults to ``kernel`` with its length scale.
    regularization : float or "loo", default 1e-3
        lambda >= 0, or ``"loo"`` to select it (and the length scales, see ``length_scales``)
        by leave-one-out (needs at least 2 samples; with none, lambda plays no role).
    standardize : bool, default False
        Divide every state and input dimension by its standard deviation over the sample
        before applying the kernels (for dimensions of very different magnitudes).
    regularization_grid : sequence of float, optional
        lambda values searched when ``regularization="loo"``, as given. Default: start on
        ``logspace(-10, 0, 21)`` and widen by two decades while the optimum sits on an edge.
    length_scale_grid : sequence of float, optional
        Length scales searched when ``regularization="loo"``, as given: one value shared by both
        kernels (every pair with lambda scored, ``length_scales="shared"``), or the grid of each
        length scale (``"separate"``, ``"per_dimension"``). Default: grids derived from the data.
    length_scales : {None, "fixed", "shared", "separate", "per_dimension"}, default None
        Which ``length_scale`` hyperparameters ``"loo"`` selects: none, one for both kernels, one
        each for the state and input kernels, or one per dimension (about ``(n_states +
        n_inputs) / 2`` times the cost). None: ``"shared"`` with a ``length_scale_grid``, else
        ``"separate"`` without given kernels, else ``"fixed"``. Algorithm and cost:
        :mod:`pikempc.embedding.search`; an edge warns (:class:`~pikempc.SelectionAtGridEdgeWarning`).
    selection_subsample : int or None, default 1000
        The automatic search selects the length scales on at most this many random samples, then
        lambda on all samples (Nystroem approximation); None: all samples throughout.
    form : {"residual", "paper"}, default "residual"
        How a cost is embedded (PAPER.md section 6). ``"paper"``: the regression of the cost
        differences at the samples, ``(c(Y) - c(F~))^T W K + c(f~)``. ``"residual"``: the
        residual distribution applied at the query's own prior prediction,
        ``c(f~) + sum_i beta_i [c(f~ + r_i) - c(f~)]`` with ``r_i = y_i - f~_i`` and
        ``beta = W K``. Both give the same mean prediction; without a prior both are the
        data-driven embedding.
    fallback : {"auto", True, False}, default "auto"
        Shrink the correction to the prior by the data support ``s(x, u)`` (in [0, 1], 1 near
        the samples, 0 far from them; :mod:`pikempc.embedding.fallback`), so that the embedding
        falls back to its prior where there is no data: every embedded quantity is the prior
        term plus ``s`` times the correction. ``"auto"``: when the support needs at most
        ``AUTO_MAX_RANK`` (50) landmarks (a kernel narrower than that already vanishes away from
        the samples); True: always; False: never (the paper's estimator). Only with a prior.
    rank : int or None, default None
        None: the exact embedding (O(M^3) fit, O(M) per query). An int r < M: the low-rank
        (Nystroem) embedding on r landmark samples (:mod:`pikempc.embedding.low_rank`): O(M r^2)
        fit, O(M d + r^2) memory, O(r) per query. r >= M gives the exact embedding.
    max_samples : int or None, default None
        A window: ``fit`` keeps the last ``max_samples`` samples, :meth:`update` forgets the oldest
        beyond it. None: every sample is kept.
    verbose : bool, default False
        Show a progress bar (tqdm, on stderr) of the leave-one-out selection in ``fit``.

    Attributes
    ----------
    n_samples_ : int
    n_features_ : int
        Length of the feature vector ``K(x, u)``: ``n_samples_`` (exact) or the number of landmarks (low rank).
    representation_ : Representation
        The feature space (features, symbolic features, solves); consumers size by ``n_features_``.
    form_ : str
        The form in use: ``form``, or ``"paper"`` without a prior (where both forms coincide).
    coef_ : ndarray of shape (n_features, n_outputs)
        ``W (Y - F~)``, so that the mean prediction is ``f~(x, u) + K(x, u)^T coef_``.
    regularization_ : float
        The lambda in use (selected, if ``"loo"``).
    kernel_ : Kernel
        The joint kernel on ``[x, u] / feature_scale_``.
    feature_scale_ : ndarray of shape (n_states + n_inputs,)
    fallback_rank_ : int or None
        The number of landmarks of the support that shrinks the correction; None: no shrinkage.
    selection_ : HyperparameterSelection, LeaveOneOutResult or None
        The leave-one-out selection: a :class:`~pikempc.HyperparameterSelection` from the
        automatic length-scale search, a :class:`~pikempc.LeaveOneOutResult` from the exhaustive
        one (``length_scales="fixed"``, or a ``length_scale_grid`` shared by both kernels).
    """

    def __init__(
        self,
        prior: Any = None,
        *,
        kernel: Kernel | None = None,
        input_kernel: Kernel | None = None,
        regularization: float | str = 1e-3,
        standardize: bool = False,
        regularization_grid: Sequence[float] | None = None,
        length_scale_grid: Sequence[float] | None = None,
        form: str = "residual",
        length_scales: str | None = None,
        selection_subsample: int | None = SUBSAMPLE,
        fallback: bool | str = "auto",
        rank: int | None = None,
        max_samples: int | None = None,
        verbose: bool = False,
    ) -> None:
        self.prior = prior
        self.kernel = kernel
        self.input_kernel = input_kernel
        self.regularization = regularization
        self.standardize = standardize
        self.regularization_grid = regularization_grid
        self.length_scale_grid = length_scale_grid
        self.form = form
        self.length_scales = length_scales
        self.selection_subsample = selection_subsample
        self.fallback = fallback
        self.rank = rank
        self.max_samples = max_samples
        self.verbose = verbose

    def __repr__(self) -> str:
        kind = "physics-informed" if self.prior is not None else "data-driven"
        text = f"KernelEmbedding({kind}, kernel={self.kernel!r}, regularization={self.regularization!r}, form={self.form!r}"
        if getattr(self, "selection_", None) is not None:
            text += ", selected: " + describe_selection(self.regularization_, self.kernel_)
        if getattr(self, "fallback_rank_", None) is not None:
            text += f", falls back to the prior by the data support ({self.fallback_rank_} landmarks)"
        return text + ")"

    # ------------------------------------------------------------------------------ fit
    def fit(self, X: Any, U: Any = None, Y: Any = None, **kwargs: Any) -> "KernelEmbedding":
        """Fit to samples ``y_i ~ Q(. | x_i, u_i)``.

        Parameters
        ----------
        X : array_like of shape (M, n_states)
        U : array_like of shape (M, n_inputs), optional
            None for an autonomous system.
        Y : array_like of shape (M, n_outputs)
            Observed next states (or any output, e.g. flattened trajectories).

        Returns
        -------
        self
        """
        check_kwargs_empty(kwargs, "KernelEmbedding.fit()")
        if Y is None:
            raise TypeError("KernelEmbedding.fit() missing the targets Y: call fit(X, U, Y) or fit(X, Y=Y)")
        prior = as_prior(self.prior)
        lam = check_regularization(self.regularization)
        if self.form not in FORMS:
            raise ValidationError(f"form: expected one of {list(FORMS)}, got {self.form!r}")
        check_fallback(self.fallback)
        rank = check_rank(self.rank)
        X = as_samples(X, "X")
        U = np.zeros((X.shape[0], 0)) if U is None else as_samples(U, "U", n_samples=X.shape[0])
        Y = as_samples(Y, "Y", n_samples=X.shape[0])
        drop = window(X.shape[0], check_max_samples(self.max_samples))
        X, U, Y = X[drop:], U[drop:], Y[drop:]
        M = X.shape[0]
        if prior is not None:
            prior.check_dimensions(X.shape[1], U.shape[1])
        prior_Y = prior(X, U, Y.shape[1], targets="Y") if (prior is not None and M) else np.zeros_like(Y)
        targets = Y - prior_Y
        self._forget()
        self.n_states_, self.n_inputs_, self.n_outputs_ = X.shape[1], U.shape[1], Y.shape[1]
        self.n_samples_ = M
        self.prior_ = prior
        self.form_ = self.form if prior is not None else "paper"
        self.X_, self.U_, self.Y_, self.prior_Y_ = X, U, Y, (prior_Y if prior is not None else None)
        self.feature_scale_ = feature_scale(np.hstack([X, U])) if self.standardize else np.ones(X.shape[1] + U.shape[1])
        self.Z_ = np.hstack([X, U]) / self.feature_scale_
        kernels = self._base_kernels()
        check_kernel_dimensions(kernels, self.n_states_, self.n_inputs_)
        joint = self._joint(kernels)
        self.selection_: HyperparameterSelection | LeaveOneOutResult | None = None
        given = self.kernel is not None or self.input_kernel is not None
        mode = resolve_length_scales(self.length_scales, self.length_scale_grid, given, self.regularization)
        if lam == "loo" and M == 1:
            raise ValidationError("regularization='loo': leave-one-out needs at least 2 samples, got 1; give lambda explicitly")
        low_rank = is_low_rank(rank, M)
        if lam == "loo" and M > 1 and not (low_rank and mode == "fixed"):
            self.selection_, joint = self._select(joint, targets, mode)
            lam = "loo" if low_rank else self.selection_.regularization  # low rank: lambda on its own system
        self.kernel_ = joint
        self.representation_, self.selection_, self.regularization_ = build_representation(
            joint, self.Z_, self.feature_scale_, lam, rank=rank, fallback=self.fallback if prior is not None else False,
            targets=targets, selection=self.selection_, regularization_grid=self.regularization_grid,
        )
        self.fallback_rank_ = getattr(self.representation_, "fallback_rank", None)
        self.coef_ = self.representation_.coefficients(targets)
        self.data_version_ = 0
        return self

    def update(self, X: Any, U: Any = None, Y: Any = None) -> "KernelEmbedding":
        """Append transitions without refitting (hyperparameters kept; :mod:`pikempc.embedding.online`).

        Controllers built on this embedding use the new data from their next step on
        (``data_version_`` counts the updates). A rejected update leaves the embedding unchanged.

        Parameters
        ----------
        X, U, Y : array_like
            New samples, as for :meth:`fit` (``U`` None for an autonomous system).

        Returns
        -------
        self
        """
        online_update(self, X, U, Y)
        return self

    def _base_kernels(self) -> tuple[Kernel, Kernel]:
        kernel = GaussianKernel(1.0) if self.kernel is None else self.kernel
        input_kernel = kernel if self.input_kernel is None else self.input_kernel
        for name, k in (("kernel", kernel), ("input_kernel", input_kernel)):
            if not isinstance(k, Kernel):
                raise TypeError(f"{name}: expected a pikempc Kernel, got {type(k).__name__}")
        return kernel, input_kernel

    def _select(self, joint: Kernel, targets: np.ndarray, mode: str) -> tuple[HyperparameterSelection | LeaveOneOutResult, Kernel]:
        """The leave-one-out selection and the joint kernel with the selected length scales."""
        with tqdm(disable=not self.verbose, desc="leave-one-out", unit=" Gram", leave=True) as bar:
            result = select_hyperparameters(
                joint, self.Z_, targets, mode=mode, regularization_grid=self.regularization_grid, length_scale_grid=self.length_scale_grid,
                subsample=self.selection_subsample, shared=lambda joint, ell: with_shared_length_scale(joint, ell, self.input_kernel is not None),
                progress=bar,
            )
            bar.set_description(f"leave-one-out: lambda={result[0].regularization:.3g}")
        return result

    def _joint(self, kernels: tuple[Kernel, Kernel]) -> Kernel:
        """The joint kernel on ``[x, u]``: the state kernel alone, or its product with the input kernel, built from
        copies of the given kernels (``type(k)(**k.get_params())``): changing a kernel after ``fit`` changes nothing fitted."""
        first, second = (type(k)(**k.get_params()) for k in kernels)
        return first if self.n_inputs_ == 0 else ProductKernel(first, second, split=self.n_states_)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Feature weights of values on the samples: ``W rhs = (G + lambda I)^{-1} rhs`` (W is never formed).

        Parameters
        ----------
        rhs : ndarray of shape (n_samples,) or (n_samples, k)
            E.g. a cost on the samples. Controllers ask :meth:`embed` for an :class:`~pikempc.EmbeddedCost` instead.

        Returns
        -------
        ndarray of shape (n_features,) or (n_features, k)
        """
        self.check_fitted()
        return self.representation_.solve(rhs)

    def _forget(self) -> None:
        for name in [n for n in vars(self) if n.endswith("_") and not n.startswith("_")]:
            delattr(self, name)
