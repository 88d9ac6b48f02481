r"""The embedded expectation of a cost: the one place that turns a cost into expected values.

For a fitted embedding with representation ``K(x, u)`` (:mod:`.representation`), samples
``y_i``, prior predictions ``f~_i = f~(x_i, u_i)``, residuals ``r_i = y_i - f~_i`` and a cost
``c(y; reference)``, the two forms (``KernelEmbedding(form=...)``, PAPER.md sections 3 and 6) are

.. math:: \text{paper:}\quad \mathbb E[c(y) \mid x, u] \approx a(\mathrm{ref})^\top K(x, u) + c(\tilde f(x, u); \mathrm{ref}),
          \qquad a = W\,(\mathbf c - \tilde{\mathbf c}),

.. math:: \text{residual:}\quad \mathbb E[c(y) \mid x, u] \approx c(\tilde f) + \sum_i \beta_i(x, u)
          \bigl[c(\tilde f + r_i) - c(\tilde f)\bigr], \qquad \beta = W K(x, u),\ \tilde f = \tilde f(x, u)

(without a prior both are the data-driven embedding ``a^T K`` with ``a = W c``). For a cost
quadratic in y (constant Hessian H, detected symbolically; e.g. any tracking cost) the residual
form is exactly ``c(f~) + dc/dy(f~) . m + v`` with the mean correction ``m = coef^T K`` and the
embedded spread ``v = K^T W q``, ``q_i = r_i^T H r_i / 2`` (a basis solved once, O(n_features)
per query). For other costs the numeric values are exact (they need ``beta`` itself,
O(n_features^2) per query), and the CasADi expression is the second-order expansion in the
residuals, ``c(f~) + dc/dy . m + tr(d^2c/dy^2 S) / 2`` with the embedded second moment
``S = K^T W [r_i r_i^T]`` (exact for quadratic costs; the NLPs stay O(n_features n_outputs^2)).
:class:`EmbeddedCost` gives the weights ``a``, values at ``(X, U)``, the CasADi
expression (its data as constants or as NLP parameters, :meth:`EmbeddedCost.symbolic_arrays`) and the
evaluator over an action set (:meth:`EmbeddedCost.over_actions`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ..base.errors import ValidationError
from ..base.symbolic_arrays import SymbolicArray, SymbolicArrays
from ..base.validation import as_point
from ..tools.costs import Cost
from .action_costs import ActionBasis, ActionCosts

if TYPE_CHECKING:  # pragma: no cover
    from .estimator import KernelEmbedding

__all__ = ["EmbeddedCost"]

_NO_WEIGHTS = np.zeros(0)
_NO_WEIGHTS.setflags(write=False)


class EmbeddedCost:
    r"""The embedded expectation ``J(x, u; reference)`` of one cost, in the embedding's form (module notes).

    Built by :meth:`KernelEmbedding.embed` (do not construct directly). In the paper form
    ``J = a(reference)^T K(x, u) + c(f~(x, u); reference)``, exact for given weights; derivatives in
    the reference through :attr:`function` hold the weights fixed. In the residual form the
    expression takes no weights (``n_weights == 0``).

    Parameters
    ----------
    embedding : KernelEmbedding
        Fitted; the embedded cost follows its :meth:`~KernelEmbedding.update` calls (:meth:`sync`).
    cost : Cost
        Checked on the embedding's samples.

    Attributes
    ----------
    cost : Cost
    n_reference : int
    form : str
        ``"paper"`` or ``"residual"`` (the embedding's ``form_``).
    n_weights : int
        The number of per-reference feature weights the expression takes: the embedding's
        ``n_features`` in the paper form, 0 in the residual form (its weights depend on the
        query's prior prediction and are built into the expression).
    """

    def __init__(self, embedding: "KernelEmbedding", *, cost: Cost) -> None:
        embedding.check_fitted()
        self.embedding, self.cost = embedding, cost
        self.n_reference = cost.n_reference
        self.form = embedding.form_
        cost.check_on(embedding.Y_)
        self._forget()

    def _forget(self) -> None:
        """Drop everything solved from the samples (after :meth:`KernelEmbedding.update`)."""
        emb = self.embedding
        self._version = emb.data_version_
        self.n_weights = emb.representation_.n_features if self.form == "paper" else 0
        self._fixed = self._basis = self._spread_basis = self._moments = self._R = None
        self._function: ca.Function | None = None

    def sync(self) -> bool:
        """Catch up with the embedding's updates (every public method calls it).

        Returns
        -------
        bool
            True if the embedding changed since (the solved parts are then dropped), else False.
        """
        if self._version == self.embedding.data_version_:
            return False
        self._forget()
        return True

    def __repr__(self) -> str:
        return f"EmbeddedCost({self.cost!r}, n_weights={self.n_weights})"

    # ----------------------------------------------------------------- weights
    def _reference(self, reference: Any) -> np.ndarray:
        if self.n_reference == 0 and reference is None:
            return np.zeros(0)
        return as_point(reference, "reference", self.n_reference)

    def weights(self, reference: Any = None) -> np.ndarray:
        """The feature weights ``a(reference) = W (c(Y) - c(F~))``, shape (n_weights,).

        Solved once for a cost without reference; affine in the reference for a quadratic cost
        (``B`` solved once, O(n_weights n_reference) per call); otherwise one solve per call.

        Parameters
        ----------
        reference : array_like of shape (n_reference,), optional
            None for a cost without reference.

        Returns
        -------
        ndarray of shape (n_weights,)
            Empty in the residual form.
        """
        return self.weights_at(self._reference(reference))

    def weights_at(self, reference: np.ndarray) -> np.ndarray:
        """:meth:`weights` for an already validated reference (hot path of the controllers).

        Parameters
        ----------
        reference : ndarray of shape (n_reference,)

        Returns
        -------
        ndarray of shape (n_weights,)
            Read-only for a cost without reference (solved once); empty in the residual form.
        """
        self.sync()
        if self.form == "residual":
            return _NO_WEIGHTS
        if self.n_reference == 0:
            if self._fixed is None:
                self._fixed = self._solve(reference)
                self._fixed.setflags(write=False)
            return self._fixed
        if self.cost.quadratic is not None:
            wz = self.cost.quadratic.weights * reference
            return self._quadratic_basis() @ np.concatenate([[1.0], -2.0 * wz, [float(wz @ reference)]])
        return self._solve(reference)

    def _solve(self, reference: np.ndarray) -> np.ndarray:
        emb = self.embedding
        values = self.cost.values(emb.Y_, reference)
        if emb.prior_Y_ is not None:
            values = values - self.cost.values(emb.prior_Y_, reference)
        return emb.representation_.solve(values)

    def _quadratic_basis(self) -> np.ndarray:
        r"""``B = W [q, S, 1]`` (n_weights, n_reference + 2), solved once.

        With :math:`s(y)` the selected outputs and :math:`D = \mathrm{diag}(w)`,
        :math:`c(y; z) = s^\top D s - 2 z^\top D s + z^\top D z`, so
        :math:`a(z) = W q - 2 W S D z + (z^\top D z)\, W\mathbf 1\,[\text{no prior}]` with
        :math:`q_i = s(y_i)^\top D s(y_i) - s(\tilde f_i)^\top D s(\tilde f_i)` and
        :math:`S_{ik} = s_k(y_i) - s_k(\tilde f_i)`.
        """
        if self._basis is None:
            emb, form = self.embedding, self.cost.quadratic
            s = emb.Y_[:, form.indices]
            q = (s * s) @ form.weights
            if emb.prior_Y_ is not None:
                s_prior = emb.prior_Y_[:, form.indices]
                q = q - (s_prior * s_prior) @ form.weights
                s = s - s_prior
            ones = np.full((s.shape[0], 1), 0.0 if emb.prior_Y_ is not None else 1.0)
            self._basis = emb.representation_.solve(np.hstack([q[:, None], s, ones]))
        return self._basis

    # ----------------------------------------------------------------- residual form
    @property
    def _residuals(self) -> np.ndarray:
        """``R = Y - F~`` (n_samples, n_outputs), formed once (the residual form's hot path reuses it)."""
        if self._R is None:
            self._R = self.embedding.Y_ - self.embedding.prior_Y_
        return self._R

    def _residual_basis(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(active, [coef[:, active], W q])`` for a cost quadratic in y: the outputs it depends on and the
        basis (n_features, n_active + 1), ``q_i = r_i^T H r_i / 2`` (H its constant Hessian), solved once;
        None for any other cost."""
        if self._spread_basis is None:
            emb = self.embedding
            H = self.cost.hessian(emb.n_outputs_)
            if H is None:
                return None
            R = self._residuals
            spread = 0.5 * np.einsum("ij,jk,ik->i", R, H, R)
            active = self.cost.active_outputs(emb.n_outputs_)
            self._spread_basis = (active, np.hstack([emb.coef_[:, active], emb.representation_.solve(spread)[:, None]]))
        return self._spread_basis

    def residual_values(
        self,
        prior: np.ndarray,
        reference: np.ndarray,
        project: Callable[[np.ndarray], np.ndarray],
        features: Callable[[], np.ndarray],
        finite: bool = True,
    ) -> np.ndarray:
        """The residual form at n queries.

        Parameters
        ----------
        prior : ndarray of shape (n, n_outputs)
            The queries' prior predictions.
        reference : ndarray of shape (n_reference,)
        project : callable
            ``project(B)`` gives ``K^T B`` (n, k) for the queries' features and a basis B
            (n_features, k). A cost quadratic in y needs only that: exactly
            ``c(f~) + dc/dy(f~) . m + v``, with the mean correction ``m`` (on the outputs the
            cost depends on) and the embedded spread ``v``.
        features : callable
            ``features()`` gives the queries' feature rows (n, n_features); any other cost needs
            ``beta = W K``, O(n_features^2) per query.
        finite : bool, default True
            Passed to :meth:`Cost.values`: False returns non-finite costs instead of raising.

        Returns
        -------
        ndarray of shape (n,)
        """
        self.sync()
        emb = self.embedding
        base = self.cost.values(prior, reference, finite=finite)
        if not emb.representation_.n_features:
            return base
        quadratic = self._residual_basis()
        if quadratic is not None:
            active, basis = quadratic
            m = project(basis)  # (n, n_active + 1): K^T [coef, W q]
            gradient = self.cost.gradient_values(prior, reference)[:, active]
            return base + np.einsum("ij,ij->i", gradient, m[:, :-1]) + m[:, -1]
        R = self._residuals
        n, M = prior.shape[0], R.shape[0]
        shifted = self.cost.values((prior[:, None, :] + R[None, :, :]).reshape(n * M, -1), reference, finite=finite).reshape(n, M)
        beta = emb.representation_.sample_weights(features())
        return base + np.einsum("ij,ij->i", beta, shifted - base[:, None])

    # ----------------------------------------------------------------- values
    def __call__(self, X: Any, U: Any = None, reference: Any = None) -> np.ndarray:
        """Numeric ``J`` for every row of X (and U), array of shape (n,)."""
        self.sync()
        emb = self.embedding
        X, U = emb._inputs(X, U)
        r = self._reference(reference)
        features = emb.representation_.features(np.hstack([X, U]))
        prior = emb._prior(X, U)
        if self.form == "residual":
            return self.residual_values(prior, r, lambda B: features @ B, lambda: features)
        value = features @ self.weights_at(r)
        return value if prior is None else value + self.cost.values(prior, r)

    # ----------------------------------------------------------------- symbolic
    def symbolic_arrays(self) -> SymbolicArrays:
        """The data of :meth:`expression` beyond the embedding's own, as named arrays (for NLP parameters).

        Returns
        -------
        dict of str to SymbolicArray
            The residual form's ``basis`` (a cost quadratic in y) or ``moments`` (rows ``"features"``);
            empty in the paper form (its weights are an argument) and without samples.
        """
        self.sync()
        if self.form != "residual" or not self.embedding.representation_.n_features:
            return {}
        quadratic = self._residual_basis()
        if quadratic is not None:
            return {"basis": SymbolicArray(quadratic[1], rows="features")}
        return {"moments": SymbolicArray(self._moment_basis(), rows="features")}

    def expression(self, x: Any, u: Any, reference: Any, weights: Any, terms: tuple[Any, Any] | None = None, arrays: Any = None) -> Any:
        """``J`` on CasADi columns (for building an NLP).

        Parameters
        ----------
        x, u : casadi.SX or casadi.MX
            Columns of n_states and n_inputs entries.
        reference : casadi.SX, casadi.MX or array_like
            A column of n_reference entries.
        weights : casadi.SX, casadi.MX or array_like
            The feature weights (n_weights entries; see :meth:`weights`), unused in the residual form.
        terms : tuple, optional
            ``(K(x, u), f~(x, u))`` from :meth:`KernelEmbedding.symbolic_terms`, so that an NLP
            needing them for several expressions builds each once.
        arrays : mapping of str to CasADi matrices, optional
            Forms of :meth:`symbolic_arrays` (e.g. NLP parameters) instead of constants; ``terms`` built from the embedding's.

        Returns
        -------
        casadi.SX or casadi.MX
            A scalar.
        """
        self.sync()
        features, prior = self.embedding.symbolic_terms(x, u) if terms is None else terms
        if self.form == "residual":
            return self._residual_expression(features, prior, reference, arrays)
        value = ca.dot(weights, features) if features.numel() else 0
        if prior is not None:
            value = value + self.cost.symbolic(prior, reference)
        return value

    def _moment_basis(self) -> np.ndarray:
        """``[coef, W vec(r r^T)]`` (n_features, n_outputs + n_outputs^2): the embedded residual mean and
        second moment (for the symbolic residual form of a cost that is not quadratic in y), solved once."""
        if self._moments is None:
            emb = self.embedding
            R = self._residuals
            outer = np.einsum("ij,ik->ijk", R, R).reshape(R.shape[0], -1)
            self._moments = np.hstack([emb.coef_, emb.representation_.solve(outer)])
        return self._moments

    def _residual_expression(self, features: Any, prior: Any, reference: Any, arrays: Any) -> Any:
        n = self.embedding.n_outputs_
        base = self.cost.symbolic(prior, reference)
        if not features.numel():
            return base
        quadratic = self._residual_basis()
        if quadratic is not None:  # exact: c(f~) + dc/dy . m + v
            active, basis = quadratic
            m = ca.mtimes((ca.DM(basis) if arrays is None else arrays["basis"]).T, features)  # (n_active + 1, 1)
            k = active.shape[0]
            return base + ca.dot(self.cost.gradient(prior, reference)[[int(i) for i in active]], m[:k]) + m[k]
        # any other cost: the second-order expansion in the residuals (exact up to third order),
        # O(n_features n_outputs^2) per evaluation instead of the O(n_features^2) of beta itself
        m = ca.mtimes((ca.DM(self._moment_basis()) if arrays is None else arrays["moments"]).T, features)  # (n + n^2, 1)
        second = ca.reshape(m[n:], n, n)
        return base + ca.dot(self.cost.gradient(prior, reference), m[:n]) + 0.5 * ca.sum1(ca.sum2(self.cost.hessian_expression(prior, reference) * second))

    @property
    def function(self) -> ca.Function:
        """``(x, u, reference, weights) -> J``, built once."""
        self.sync()
        if self._function is None:
            emb = self.embedding
            x, u = ca.SX.sym("x", emb.n_states_), ca.SX.sym("u", emb.n_inputs_)
            reference, a = ca.SX.sym("reference", self.n_reference), ca.SX.sym("weights", self.n_weights)
            J = self.expression(x, u, reference, a)
            self._function = ca.Function("embedded_cost", [x, u, reference, a], [J], ["x", "u", "reference", "weights"], ["J"])
        return self._function

    @property
    def cost_function(self) -> ca.Function:
        """``(y, reference) -> c``."""
        return self.cost.function(self.embedding.n_outputs_)

    def check_same(self, other: "EmbeddedCost", n_rows: int = 5, seed: int = 0) -> None:
        """Raise ValidationError unless ``other`` embeds the same cost.

        Compares the weights (paper form) or the embedded values (residual form), and the costs
        on a few samples, at reference 0 and at two seeded random references.

        Parameters
        ----------
        other : EmbeddedCost
            On the same embedding (e.g. a warm start's numeric cost against this CasADi one).
        n_rows : int, default 5
            The number of samples compared (evenly spaced).
        seed : int, default 0
            Seed of the random references.
        """
        gen = np.random.default_rng(seed)
        references = [np.zeros(self.n_reference)] + [gen.standard_normal(self.n_reference) for _ in range(2)]
        Y = self.embedding.Y_
        rows = np.unique(np.linspace(0, Y.shape[0] - 1, min(n_rows, Y.shape[0])).astype(int)) if Y.shape[0] else np.zeros(0, int)
        emb = self.embedding
        for z in references:
            if self.form == "paper":
                mine, theirs, what = self.weights_at(z), other.weights_at(z), "sample weights"
            else:  # the residual form has no per-reference weights: compare embedded values at the samples
                X, U = emb.X_[rows], emb.U_[rows]
                mine, theirs, what = self(X, U, z if self.n_reference else None), other(X, U, z if self.n_reference else None), "embedded values"
            scale = max(1.0, float(np.max(np.abs(theirs), initial=0.0)))
            if not np.allclose(mine, theirs, rtol=1e-8, atol=1e-8 * scale):
                raise ValidationError(f"cost: expected the CasADi form of the warm start's cost, got one whose {what} differ (at reference {np.round(z, 4).tolist()})")
            numeric, symbolic = other.cost.values(Y[rows], z), self.cost.values(Y[rows], z)
            if rows.size and not np.allclose(symbolic, numeric, rtol=1e-8, atol=1e-10 * max(1.0, float(np.max(np.abs(numeric))))):
                i = int(np.argmax(np.abs(symbolic - numeric)))
                raise ValidationError(
                    f"cost: expected the CasADi form of the warm start's cost, got one whose values differ on the samples: at "
                    f"Y_[{rows[i]}] with reference {np.round(z, 4).tolist()} the numeric cost is {numeric[i]:.6g}, the CasADi cost {symbolic[i]:.6g}"
                )

    # ----------------------------------------------------------------- action sets
    def over_actions(self, actions: np.ndarray, jit: bool = False, *, share: ActionCosts | None = None) -> ActionCosts:
        """The factored evaluator of this cost over a finite action set.

        Parameters
        ----------
        actions : ndarray of shape (P, n_inputs)
            Validated actions.
        jit : bool, default False
            Compile the prior's batched step with CasADi's JIT.
        share : ActionCosts, optional
            Reuse the step-invariant parts (input Gram, batched prior) of another evaluator on
            the same embedding and actions.

        Returns
        -------
        ActionCosts
            Its ``values(x, reference)`` gives the expected cost of every action, shape (P,).
        """
        basis = share.basis if share is not None else ActionBasis(self.embedding, actions, jit)
        return ActionCosts(self, basis)
