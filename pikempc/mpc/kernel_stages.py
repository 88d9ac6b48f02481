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

With the fallback's support (:mod:`pikempc.embedding.fallback`) the features are shrunk by
:math:`s(z) = k_L^\top Q k_L` on its landmarks, and the three follow by the product rule from
:math:`s`, :math:`\nabla s = 2 (\partial k_L)^\top Q k_L` and
:math:`\nabla^2 s = 2 (\partial k_L)^\top Q (\partial k_L) + 2 \sum_j (Q k_L)_j \nabla^2 k_{L,j}`.

CasADi's automatic differentiation of the same expression runs at about one multiply-add per
nanosecond in its generated code (0.28 ms of the 0.4 ms of a compiled QP at M = 500, H = 10 on the
unicycle); these loops over contiguous columns do the horizon's stages in a few microseconds
each (the QP data 0.11 ms against 0.28 ms; with a support of 50 landmarks 0.21 against 0.84 ms).
Everything else in the QP data (the prior, the costs, the other constraints) stays CasADi's
derivatives of the NLP with ``coef`` set to zero, and the sum is checked against CasADi's derivatives of
the whole NLP when the compiled controller is built (:meth:`GaussianStages.check`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..embedding.fallback import FallbackRepresentation
from ..embedding.representation import CentredRepresentation
from .transcription import Transcription

__all__ = ["GaussianStages", "stage_source", "STAGE_FLAGS"]

#: The data arrays of a Gaussian-kernel mean, and of the fallback's support that may shrink it.
_ARRAYS = ("features.origin", "features.scaled", "features.bias", "coef")
_SUPPORT_ARRAYS = ("support.origin", "support.scaled", "support.bias", "support_quadratic")


def _sparsity(nrow: int, ncol: int) -> str:
    """A dense pattern in CasADi's compressed-column form, as a C initialiser."""
    entries = [nrow, ncol, *(nrow * j for j in range(ncol + 1)), *(list(range(nrow)) * ncol)]
    return "{" + ", ".join(map(str, entries)) + "}"


def stage_source(name: str, n: int, d: int, nx: int, H: int, r: int = 0) -> str:
    """C source of the CasADi external function ``name``: ``(V, Lam, C, b, coef[, VS, CS, BS, Q]) -> (kappa, J, HL)``.

    Inputs (dense, column-major): ``V`` (d x H) the stages' scaled points, ``Lam`` (nx x H) their
    multipliers, ``C`` (n x d) the scaled centres, ``b`` (n) the biases, ``coef`` (n x nx); with a
    support of ``r`` landmarks (``r > 0``) the features are shrunk by ``s = k_L^T Q k_L`` on the
    landmarks' own scaled points ``VS`` (d x H), centres ``CS`` (r x d), biases ``BS`` (r) and ``Q``
    (r x r). Outputs: ``kappa`` (nx x H), ``J`` (nx*d x H, each stage's nx x d Jacobian with
    respect to ``v``, column-major) and ``HL`` (d*d x H, each stage's Hessian of ``Lam_k^T kappa``).
    """
    shapes_in = [(d, H), (nx, H), (n, d), (n, 1), (n, nx)] + ([(d, H), (r, d), (r, 1), (r, r)] if r else [])
    shapes_out = [(nx, H), (nx * d, H), (d * d, H)]
    n_in = len(shapes_in)
    patterns = "\n".join(f"static const casadi_int {name}_s{i}[] = {_sparsity(*s)};" for i, s in enumerate(shapes_in + shapes_out))
    patterns += (f"\nstatic const casadi_int* {name}_in[] = {{{', '.join(f'{name}_s{i}' for i in range(n_in))}}};"
                 f"\nstatic const casadi_int* {name}_out[] = {{{', '.join(f'{name}_s{n_in + i}' for i in range(3))}}};")
    work = n * (2 + nx + d) + r * (2 + 2 * d)
    support = "" if not r else f"""
    {{ /* the support s = k_L^T Q k_L and the product rule: kappa s */
      const casadi_real *VS = arg[5], *CS = arg[6], *BS = arg[7], *Q = arg[8];
      casadi_real *KL = w + {n * (2 + nx + d)}, *QK = KL + {r}, *DL = QK + {r}, *QD = DL + {r * d};
      casadi_real vs[{d}], gs[{d}], hs[{d * d}], gl[{d}], halfs = 0., sv = 0., lk = 0.;
      for (j = 0; j < {d}; ++j) {{ vs[j] = VS ? VS[j + s * {d}] : 0.; halfs += 0.5 * vs[j] * vs[j]; gs[j] = 0.; }}
      for (i = 0; i < {r}; ++i) KL[i] = (BS ? BS[i] : 0.) - halfs;
      if (CS) for (j = 0; j < {d}; ++j) {{ const casadi_real *cj = CS + j * {r}, vj = vs[j]; for (i = 0; i < {r}; ++i) KL[i] += cj[i] * vj; }}
      for (i = 0; i < {r}; ++i) {{ KL[i] = exp(KL[i]); QK[i] = 0.; }}
      if (Q) for (j = 0; j < {r}; ++j) {{ const casadi_real *qj = Q + j * {r}, kj = KL[j]; for (i = 0; i < {r}; ++i) QK[i] += qj[i] * kj; }}
      for (i = 0; i < {r}; ++i) sv += KL[i] * QK[i];
      for (j = 0; j < {d}; ++j) {{
        const casadi_real *cj = CS ? CS + j * {r} : 0;
        for (i = 0; i < {r}; ++i) {{ DL[i + j * {r}] = KL[i] * ((cj ? cj[i] : 0.) - vs[j]); gs[j] += 2. * QK[i] * DL[i + j * {r}]; }}
      }}
      for (j = 0; j < {d}; ++j) {{
        casadi_real *qdj = QD + j * {r};
        for (i = 0; i < {r}; ++i) qdj[i] = 0.;
        if (Q) for (l = 0; l < {r}; ++l) {{ const casadi_real *ql = Q + l * {r}, dl = DL[l + j * {r}]; for (i = 0; i < {r}; ++i) qdj[i] += ql[i] * dl; }}
      }}
      for (j = 0; j < {d}; ++j) for (l = j; l < {d}; ++l) {{
        const casadi_real *cj = CS ? CS + j * {r} : 0, *cl = CS ? CS + l * {r} : 0;
        casadi_real acc = 0.;
        for (i = 0; i < {r}; ++i) acc += 2. * DL[i + j * {r}] * QD[i + l * {r}]
            + 2. * QK[i] * KL[i] * ((cj ? cj[i] : 0.) - vs[j]) * ((cl ? cl[i] : 0.) - vs[l]);
        if (j == l) acc -= 2. * sv;
        hs[j + l * {d}] = hs[l + j * {d}] = acc;
      }}
      for (o = 0; o < {nx}; ++o) lk += lam[o] * m[o];
      for (j = 0; j < {d}; ++j) {{ gl[j] = 0.; for (o = 0; o < {nx}; ++o) gl[j] += lam[o] * jk[o + j * {nx}]; }}
      for (j = 0; j < {d}; ++j) for (l = 0; l < {d}; ++l)
        hk[j + l * {d}] = sv * hk[j + l * {d}] + lk * hs[j + l * {d}] + gl[j] * gs[l] + gs[j] * gl[l];
      for (j = 0; j < {d}; ++j) for (o = 0; o < {nx}; ++o) jk[o + j * {nx}] = sv * jk[o + j * {nx}] + m[o] * gs[j];
      for (o = 0; o < {nx}; ++o) m[o] *= sv;
    }}"""
    return f"""/* pikempc: the Gaussian-kernel part of the RTI's QP data ({n} centres, d = {d}, nx = {nx}, H = {H}, {r} support landmarks). */
#include <math.h>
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
  casadi_real v[{d}], lam[{nx}], m[{nx}], t[{d}], jk[{nx * d}], hk[{d * d}];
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
    for (j = 0; j < {d}; ++j) {{
      const casadi_real *cj = C ? C + j * {n} : 0;
      for (o = 0; o < {nx}; ++o) {{
        const casadi_real *cko = CK + o * {n};
        casadi_real acc = 0.;
        if (cj) for (i = 0; i < {n}; ++i) acc += cko[i] * cj[i];
        jk[o + j * {nx}] = acc - m[o] * v[j];
      }}
    }}
    for (j = 0; j < {d}; ++j) for (l = j; l < {d}; ++l) {{
      const casadi_real *wcj = WC + j * {n}, *cl = C ? C + l * {n} : 0;
      casadi_real acc = 0.;
      if (cl) for (i = 0; i < {n}; ++i) acc += wcj[i] * cl[i];
      acc += -t[j] * v[l] - v[j] * t[l] + sw * v[j] * v[l] - (j == l ? sw : 0.);
      hk[j + l * {d}] = hk[l + j * {d}] = acc;
    }}{support}
    if (res[0]) for (o = 0; o < {nx}; ++o) res[0][o + s * {nx}] = m[o];
    if (res[1]) for (i = 0; i < {nx * d}; ++i) res[1][i + s * {nx * d}] = jk[i];
    if (res[2]) for (i = 0; i < {d * d}; ++i) res[2][i + s * {d * d}] = hk[i];
  }}
  return 0;
}}

CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return {n_in}; }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return 3; }}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{
  return i >= 0 && i < {n_in} ? {name}_in[i] : 0;
}}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{
  return i >= 0 && i < 3 ? {name}_out[i] : 0;
}}
CASADI_SYMBOL_EXPORT int {name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {{
  if (sz_arg) *sz_arg = {n_in};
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
    samples or landmarks, possibly shrunk by the fallback's support on the same kernel.
    """

    def __init__(self, transcription: Transcription, scales: np.ndarray, inverse_length: np.ndarray) -> None:
        tr = self.transcription = transcription
        sym = tr.data.symbols
        self.n, self.d = sym["features.scaled"].shape
        #: Landmarks of the fallback's support (0 without one).
        self.r = sym["support.scaled"].shape[0] if "support.scaled" in sym else 0
        self.nx, self.H = tr.n_x, tr.H
        self.scales, self.inverse_length = scales, inverse_length
        self.name = f"pikempc_gauss_{self.n}_{self.d}_{self.nx}_{self.H}_{self.r}"
        self.source = stage_source(self.name, self.n, self.d, self.nx, self.H, self.r)

    @classmethod
    def of(cls, transcription: Transcription) -> "GaussianStages | None":
        """The stages of ``transcription``, or None when its mean is not of this form.

        Parameters
        ----------
        transcription : Transcription

        Returns
        -------
        GaussianStages or None
        """
        tr = transcription
        pred = tr.problem.prediction
        if tr.symbolic != "MX" or tr.data is None or not pred.is_embedding:
            return None
        keys = {k for k in tr.data.symbols if not k.startswith(("first_step.", "chance"))}
        rep = pred.source.representation_
        if keys not in (set(_ARRAYS), set(_ARRAYS) | set(_SUPPORT_ARRAYS)) or not isinstance(rep, (CentredRepresentation, FallbackRepresentation)):
            return None
        ell = rep.gaussian_length_scales()
        if ell is None or ell.size != tr.n_x + tr.n_u or not ca.depends_on(tr.nlp["g"], tr.data.symbols["coef"]):
            return None  # (an unpickled transcription's NLP calls its Functions: its data are not symbols in it)
        inverse_length = 1.0 / ell
        return cls(tr, inverse_length / np.asarray(rep.feature_scale, dtype=float), inverse_length)

    def qp_data(self, kernel: ca.Function, nlp: dict[str, Any], lam: ca.MX, a_sparsity: ca.Sparsity, hessian: str | None = "exact") -> list[ca.MX]:
        """``[H, grad_f, A, g]`` of the RTI's QP at ``nlp["x"]`` (MX, the transcription's NLP) and
        multipliers ``lam``: CasADi's derivatives with ``coef = 0`` plus the ``kernel`` (the loaded
        :func:`stage_source` function) at the stages, ``A`` on ``a_sparsity`` (the whole ``g``'s).
        ``hessian``: ``"exact"``, ``"gauss-newton"`` (the objective's alone) or None (``[grad_f, A, g]``)."""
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
        support = []
        if self.r:
            VS = ca.repmat(ca.DM(self.scales), 1, H) * Z - ca.repmat(ca.DM(self.inverse_length) * sym["support.origin"].T, 1, H)
            support = [VS, sym["support.scaled"], sym["support.bias"], sym["support_quadratic"]]
        M, J, HL = kernel(V, Lam, sym["features.scaled"], sym["features.bias"], coef, *support)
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
        A = ca.project(ca.jacobian(g0, W) + A_kernel, a_sparsity)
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

