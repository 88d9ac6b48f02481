r"""The Gaussian-kernel part of the RTI's QP data in closed form, as C, for compiled controllers.

With multiple shooting the dynamics rows are :math:`x_{k+1} - \tilde f(z_k) - \kappa(z_k)`, where
:math:`\kappa(z) = \mathrm{coef}^\top K(z)` is the embedding's kernel part,
:math:`K_i(z) = \exp(c_i^\top v - \lVert v \rVert^2/2 + b_i)` with :math:`v = a \circ z + o` (the
fused Gaussian's scaled centres :math:`c_i`, biases :math:`b_i`, scales :math:`a` and offset
:math:`o`). Its value, Jacobian and multiplier-weighted Hessian at a stage are

.. math:: \kappa = \mathrm{coef}^\top k,\qquad
          \partial_v \kappa = (\mathrm{coef} \circ k)^\top C - \kappa v^\top,\qquad
          \partial_v^2 (\Lambda^\top \kappa) = \textstyle\sum_i w_i (c_i - v)(c_i - v)^\top - (\textstyle\sum_i w_i) I,
          \quad w = k \circ \mathrm{coef}\,\Lambda .

CasADi's automatic differentiation of the same expression runs at about one multiply-add per
nanosecond in its generated code (0.28 ms of the 0.4 ms of a compiled QP at M = 500, H = 10 on the
unicycle); these loops over contiguous columns do the horizon's stages in a few microseconds each.
Everything else in the QP data (the prior, the costs, the other constraints) stays CasADi's
derivatives of the NLP with ``coef`` set to zero, and the sum is checked against CasADi's derivatives of
the whole NLP when the compiled controller is built (:meth:`GaussianStages.check`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..embedding.representation import CentredRepresentation
from .transcription import Transcription

__all__ = ["GaussianStages", "stage_source", "STAGE_FLAGS"]

#: The data arrays of a plain Gaussian-kernel mean (anything else, e.g. a fallback's support, is not this form).
_ARRAYS = ("features.origin", "features.scaled", "features.bias", "coef")


def _sparsity(nrow: int, ncol: int) -> str:
    """A dense pattern in CasADi's compressed-column form, as a C initialiser."""
    entries = [nrow, ncol, *(nrow * j for j in range(ncol + 1)), *(list(range(nrow)) * ncol)]
    return "{" + ", ".join(map(str, entries)) + "}"


def stage_source(name: str, n: int, d: int, nx: int, H: int) -> str:
    """C source of the CasADi external function ``name``: ``(V, Lam, C, b, coef) -> (kappa, J, HL)``.

    Inputs (dense, column-major): ``V`` (d x H) the stages' scaled points, ``Lam`` (nx x H) their
    multipliers, ``C`` (n x d) the scaled centres, ``b`` (n) the biases, ``coef`` (n x nx). Outputs:
    ``kappa`` (nx x H), ``J`` (nx*d x H, each stage's nx x d Jacobian with respect to ``v``, column-major)
    and ``HL`` (d*d x H, each stage's Hessian of ``Lam_k^T kappa`` with respect to ``v``).
    """
    shapes_in = [(d, H), (nx, H), (n, d), (n, 1), (n, nx)]
    shapes_out = [(nx, H), (nx * d, H), (d * d, H)]
    patterns = "\n".join(f"static const casadi_int {name}_s{i}[] = {_sparsity(*s)};" for i, s in enumerate(shapes_in + shapes_out))
    work = n * (2 + nx + d)
    return f"""/* pikempc: the Gaussian-kernel part of the RTI's QP data ({n} centres, d = {d}, nx = {nx}, H = {H}). */
#include <math.h>
#include <string.h>
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
#ifndef CASADI_SYMBOL_EXPORT
#if defined(_WIN32)
#define CASADI_SYMBOL_EXPORT __declspec(dllexport)
#else
#define CASADI_SYMBOL_EXPORT __attribute__ ((visibility ("default")))
#endif
#endif
{patterns}

CASADI_SYMBOL_EXPORT int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{
  const casadi_real *V = arg[0], *LAM = arg[1], *C = arg[2], *B = arg[3], *COEF = arg[4];
  casadi_real *K = w, *WV = w + {n}, *CK = w + {2 * n}, *WC = w + {(2 + nx) * n};
  casadi_real v[{d}], lam[{nx}], m[{nx}], t[{d}];
  int i, j, l, o, s;
  (void) iw; (void) mem;
  for (s = 0; s < {H}; ++s) {{
    casadi_real half = 0., sw = 0.;
    for (j = 0; j < {d}; ++j) {{ v[j] = V ? V[j + s * {d}] : 0.; half += 0.5 * v[j] * v[j]; }}
    for (o = 0; o < {nx}; ++o) lam[o] = LAM ? LAM[o + s * {nx}] : 0.;
    for (i = 0; i < {n}; ++i) K[i] = (B ? B[i] : 0.) - half;
    if (C) for (j = 0; j < {d}; ++j) {{ const casadi_real *cj = C + j * {n}, vj = v[j]; for (i = 0; i < {n}; ++i) K[i] += cj[i] * vj; }}
    for (i = 0; i < {n}; ++i) {{ K[i] = exp(K[i]); WV[i] = 0.; }}
    for (o = 0; o < {nx}; ++o) {{
      casadi_real *cko = CK + o * {n}, acc = 0.;
      const casadi_real *co = COEF ? COEF + o * {n} : 0;
      for (i = 0; i < {n}; ++i) {{ cko[i] = co ? co[i] * K[i] : 0.; acc += cko[i]; WV[i] += cko[i] * lam[o]; }}
      m[o] = acc;
    }}
    for (i = 0; i < {n}; ++i) sw += WV[i];
    for (j = 0; j < {d}; ++j) {{
      const casadi_real *cj = C ? C + j * {n} : 0;
      casadi_real *wcj = WC + j * {n}, acc = 0.;
      for (i = 0; i < {n}; ++i) {{ wcj[i] = cj ? WV[i] * cj[i] : 0.; acc += wcj[i]; }}
      t[j] = acc;
    }}
    if (res[0]) for (o = 0; o < {nx}; ++o) res[0][o + s * {nx}] = m[o];
    if (res[1]) {{
      casadi_real *J = res[1] + s * {nx * d};
      for (j = 0; j < {d}; ++j) {{
        const casadi_real *cj = C ? C + j * {n} : 0;
        for (o = 0; o < {nx}; ++o) {{
          const casadi_real *cko = CK + o * {n};
          casadi_real acc = 0.;
          if (cj) for (i = 0; i < {n}; ++i) acc += cko[i] * cj[i];
          J[o + j * {nx}] = acc - m[o] * v[j];
        }}
      }}
    }}
    if (res[2]) {{
      casadi_real *HL = res[2] + s * {d * d};
      for (j = 0; j < {d}; ++j) for (l = j; l < {d}; ++l) {{
        const casadi_real *wcj = WC + j * {n}, *cl = C ? C + l * {n} : 0;
        casadi_real acc = 0.;
        if (cl) for (i = 0; i < {n}; ++i) acc += wcj[i] * cl[i];
        acc += -t[j] * v[l] - v[j] * t[l] + sw * v[j] * v[l] - (j == l ? sw : 0.);
        HL[j + l * {d}] = acc;
        HL[l + j * {d}] = acc;
      }}
    }}
  }}
  return 0;
}}

CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return 5; }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return 3; }}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{
  switch (i) {{ case 0: return {name}_s0; case 1: return {name}_s1; case 2: return {name}_s2; case 3: return {name}_s3; case 4: return {name}_s4; default: return 0; }}
}}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{
  switch (i) {{ case 0: return {name}_s5; case 1: return {name}_s6; case 2: return {name}_s7; default: return 0; }}
}}
CASADI_SYMBOL_EXPORT int {name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {{
  if (sz_arg) *sz_arg = 5;
  if (sz_res) *sz_res = 3;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = {work};
  return 0;
}}
"""


#: Flags of the stage loops when compiled for this machine (vectorised ``exp`` and reductions;
#: not ``-ffinite-math-only``, so non-finite values still propagate): measured, the ten stages at
#: M = 500 in 60-75 us against 140 us with ``-O2``.
STAGE_FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-funsafe-math-optimizations", "-fno-trapping-math")


class GaussianStages:
    """The kernel part of a transcription's dynamics, for QP data with :func:`stage_source`'s loops.

    Built by :meth:`of`, which returns None unless the transcription is on MX with the data as
    parameters and its mean is a prior plus ``coef^T K`` with a (fused) Gaussian kernel on the
    samples or landmarks (not a fallback's support).
    """

    def __init__(self, transcription: Transcription, scales: np.ndarray, inverse_length: np.ndarray) -> None:
        tr = self.transcription = transcription
        sym = tr.data.symbols
        self.n, self.d = sym["features.scaled"].shape
        self.nx, self.H = tr.n_x, tr.H
        self.scales, self.inverse_length = scales, inverse_length
        self.name = f"pikempc_gauss_{self.n}_{self.d}_{self.nx}_{self.H}"
        self.source = stage_source(self.name, self.n, self.d, self.nx, self.H)

    @classmethod
    def of(cls, transcription: Transcription) -> "GaussianStages | None":
        """The stages of ``transcription``, or None when its mean is not of this form."""
        tr = transcription
        pred = tr.problem.prediction
        if tr.symbolic != "MX" or tr.data is None or not pred.is_embedding:
            return None
        keys = set(tr.data.symbols)
        rep = pred.source.representation_
        if not set(_ARRAYS) <= keys or any(k.startswith("support") for k in keys) or not isinstance(rep, CentredRepresentation):
            return None
        if type(rep).symbolic_features is not CentredRepresentation.symbolic_features:
            return None
        ell = rep.gaussian_length_scales()
        if ell is None or ell.size != tr.n_x + tr.n_u or not ca.depends_on(tr.nlp["g"], tr.data.symbols["coef"]):
            return None  # (an unpickled transcription's NLP calls its Functions: its data are not symbols in it)
        inverse_length = 1.0 / ell
        return cls(tr, inverse_length / np.asarray(rep.feature_scale, dtype=float), inverse_length)

    def qp_data(self, kernel: ca.Function, nlp: dict[str, Any], lam: ca.MX, hessian: str | None = "exact") -> list[ca.MX]:
        """``[H, grad_f, A, g]`` of the RTI's QP at ``nlp["x"]`` (MX, the transcription's NLP) and
        multipliers ``lam``: CasADi's derivatives with ``coef = 0`` plus the ``kernel`` (the loaded
        :func:`stage_source` function) at the stages. ``hessian``: ``"exact"``, ``"gauss-newton"``
        (the objective's alone) or None (``[grad_f, A, g]``)."""
        tr, sym = self.transcription, self.transcription.data.symbols
        W, P, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        coef = sym["coef"]
        g0 = ca.substitute(g, coef, ca.MX.zeros(coef.sparsity()))
        n_u, H = tr.n_u, self.H
        U, X = ca.reshape(W[tr.u_index], n_u, H), ca.reshape(W[tr.x_index], self.nx, H)
        x0 = P[: self.nx]
        Z = ca.vertcat(ca.horzcat(x0, X[:, : H - 1]), U)  # z_k = (x_k, u_k), x_0 measured
        origin = ca.repmat(ca.DM(self.inverse_length) * sym["features.origin"].T, 1, H)
        V = ca.repmat(ca.DM(self.scales), 1, H) * Z - origin
        dyn = tr.dynamics_index
        # rows x_(k+1) - mean(z_k): the kernel part enters with -1 (its curvature only for the exact Hessian)
        Lam = -ca.reshape(lam[dyn], self.nx, H) if hessian == "exact" else ca.MX.zeros(self.nx, H)
        M, J, HL = kernel(V, Lam, sym["features.scaled"], sym["features.bias"], coef)
        g_full = ca.vertcat(g0[: dyn.start], g0[dyn] - ca.vec(M), g0[dyn.stop :])
        n_w, n_g = W.numel(), g.numel()
        A_kernel, H_kernel = ca.MX(n_g, n_w), ca.MX(n_w, n_w)
        a = ca.DM(self.scales)
        for k in range(H):
            cols = self._z_columns(k)
            inside = slice(0, self.d) if k else slice(self.nx, self.d)  # x_0 is a parameter, not in w
            rows = list(range(dyn.start + k * self.nx, dyn.start + (k + 1) * self.nx))
            A_kernel[rows, cols] = -(ca.reshape(J[:, k], self.nx, self.d) * ca.repmat(a.T, self.nx, 1))[:, inside]
            if hessian == "exact":
                H_kernel[cols, cols] = (ca.reshape(HL[:, k], self.d, self.d) * ca.mtimes(a, a.T))[inside, inside]
        A = ca.project(ca.jacobian(g0, W) + A_kernel, ca.jacobian(g, W).sparsity())
        first = [ca.gradient(f, W), A, g_full]
        if hessian is None:
            return first
        return [ca.hessian(f + ca.dot(lam, g0), W)[0] + H_kernel if hessian == "exact" else ca.hessian(f, W)[0], *first]

    def check(self, fast: ca.Function, reference: ca.Function, rtol: float = 1e-9) -> bool:
        """``fast`` (of :meth:`qp_data`) equals ``reference`` (CasADi's derivatives) at a random plan
        and multipliers on the transcription's data, to ``rtol`` of each output's largest entry."""
        tr = self.transcription
        rng = np.random.default_rng(0)
        x0 = rng.uniform(-1, 1, tr.n_x)
        p = tr.parameters(x0, np.zeros((tr.H, tr.n_r)), None)
        w = tr.pack(rng.uniform(-1, 1, (tr.H, tr.n_u)), x0 + rng.uniform(-0.1, 0.1, (tr.H, tr.n_x)), np.zeros(tr.slack_index.stop - tr.slack_index.start))
        lam = rng.uniform(-1, 1, tr.n_g)
        for a, b in zip(fast(w, p, lam), reference(w, p, lam)):
            a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
            if a.shape != b.shape or not np.all(np.abs(a - b) <= rtol * max(1.0, float(np.max(np.abs(b))))):
                return False
        return True

    def _z_columns(self, k: int) -> list[int]:
        """The entries of ``w`` of z_k = (x_k, u_k) (only u_0 at k = 0)."""
        tr = self.transcription
        u = list(range(tr.u_index.start + k * tr.n_u, tr.u_index.start + (k + 1) * tr.n_u))
        x = [] if k == 0 else list(range(tr.x_index.start + (k - 1) * self.nx, tr.x_index.start + k * self.nx))
        return x + u

