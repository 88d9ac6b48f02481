"""Compiled MPC controllers and generated C code of one MPC step (issue 12, item 2).

Both start from the NLP on **MX** symbols (:class:`~pikempc.mpc.Transcription` with
``symbolic="MX"``): the embedding's samples stay dense matrices of matrix-vector products
(parameters of the compiled functions, so that an update does not recompile; constants of the
generated C), so the C code is small and compiles in seconds. Measured at M = 500,
H = 10 on the unicycle: the RTI QP data (Hessian, gradient, Jacobian) of the SX NLP are 15 MB of
C, 21 s to compile with ``-O0`` (slower than CasADi's virtual machine) and 89 s with ``-O1`` (1.3x
faster than it); on MX 0.4 MB, 1.0 s with ``-O1``; the whole step of :func:`write_c` 0.7 MB,
generated and compiled with ``-O2`` in 3.8 to 5.4 s (two runs).

* :func:`rti_step_function`: ``iterations`` real-time-iteration QPs as **one** CasADi Function
  (QP data, the eigenvalues of the same diagonal blocks as
  :class:`~pikempc.mpc.rti.RealTimeIteration` clipped by
  :func:`~pikempc.mpc.convexify.clip_diagonal_blocks`, the QP, full step), so a compiled
  controller makes one call per step instead of three QP calls and NumPy work between them.
* :func:`compiled_qp_data`: that QP data with the Gaussian-kernel part of the mean in closed-form
  C (:mod:`pikempc.mpc.kernel_stages`), compiled into the same library.
* :func:`compile_function`: generate a Function's C code, compile it with the system C compiler
  (:func:`find_compiler`, ``$PIKEMPC_CC``, default ``gcc`` then ``cc``; flags
  :data:`COMPILE_FLAGS`) into a shared library in a temporary directory and load it
  (``casadi.external``).
* :func:`write_c`: :meth:`pikempc.MPCController.generate_c`, self-contained C source and header
  of one MPC step with the problem's constants (the embedding's data) baked in.

The nlpsol solvers compile through CasADi's own JIT (``jit``, the ``shell`` compiler), which
keeps its temporary C file and library in the working directory while the solver lives.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ..base.errors import SolverError, ValidationError
from ..control.solvers import NLPBackend, RTIScheme, generated_nlp_backend, mpc_backend, qp_backend
from .convexify import clip_diagonal_blocks
from .kernel_stages import STAGE_FLAGS, GaussianStages
from .rti import RealTimeIteration
from .transcription import Transcription

if TYPE_CHECKING:  # pragma: no cover
    from .controller import MPCController

__all__ = ["COMPILER_ENV", "COMPILE_ENV", "COMPILE_FLAGS", "find_compiler", "compile_function", "compile_sources", "compiled_qp_data",
           "rti_step_function", "write_c", "step_arguments"]

#: Environment variable naming the C compiler (a name on PATH or a path); unset: ``gcc``, then ``cc``.
COMPILER_ENV = "PIKEMPC_CC"
#: Environment variable: ``0`` makes ``compile="auto"`` (the default) run uncompiled, e.g. for a test
#: suite that builds hundreds of small controllers (``compile=True`` still compiles).
COMPILE_ENV = "PIKEMPC_COMPILE"
#: Flags of compiled controllers (``-O2``: measured once at M = 500, H = 10, three SQP iterations
#: of the RTI's QPs as one function compiled in 3.9 s and ran in 2.7 ms; with ``-O1`` 2.5 s, 5.4 ms).
COMPILE_FLAGS: tuple[str, ...] = ("-O2",)


def find_compiler() -> str | None:
    """The C compiler's path: ``$PIKEMPC_CC`` if set (None when it is not found), else ``gcc`` or ``cc`` on PATH, else None."""
    named = os.environ.get(COMPILER_ENV)
    candidates = [named] if named else ["gcc", "cc"]
    for name in candidates:
        path = shutil.which(name)
        if path is not None:
            return path
    return None


#: Compiled functions kept per process, by their C source and compiler call (the oldest dropped first).
COMPILED_CACHE_SIZE = 32
_COMPILED: dict[str, ca.Function] = {}


def compile_function(
    function: ca.Function, *, compiler: str, flags: tuple[str, ...] = COMPILE_FLAGS, link: tuple[str, ...] = (),
    sources: tuple[tuple[str, tuple[str, ...]], ...] = (),
) -> tuple[ca.Function, float]:
    """``function`` as a compiled shared library loaded with ``casadi.external``.

    Compiled once per process for the same C source and compiler call (:data:`COMPILED_CACHE_SIZE`
    kept): the embedding's data are parameters, so controllers of one problem structure (horizon,
    costs, solver options, data capacity) share their code, e.g. across the seeds of a study.

    Parameters
    ----------
    function : casadi.Function
    compiler : str
        Path of the C compiler (:func:`find_compiler`).
    flags : tuple of str
        Compiler flags (``-shared -fPIC`` and ``-lm`` are added).
    link : tuple of str
        Arguments after the source (include paths and libraries its plugins need, :attr:`QPBackend.link`).
    sources : tuple of (str, tuple of str)
        Further C sources (text) with their own flags, compiled into the same library: the external
        functions that ``function`` calls (:mod:`pikempc.mpc.kernel_stages`).

    Returns
    -------
    (casadi.Function, float)
        The loaded function (same name, inputs and outputs) and the seconds spent generating and
        compiling. A :class:`~pikempc.SolverError` with the compiler's output when it fails.
    """
    start = time.perf_counter()
    name = function.name()
    gen = ca.CodeGenerator(f"{name}.c")
    gen.add(function)
    loaded = compile_sources(name, ((gen.dump(), flags), *sources), compiler=compiler, link=link)
    return loaded, time.perf_counter() - start


def compile_sources(name: str, sources: tuple[tuple[str, tuple[str, ...]], ...], *, compiler: str, link: tuple[str, ...] = ()) -> ca.Function:
    """The CasADi function ``name`` of C ``sources`` (text, flags), compiled into one shared library
    and loaded with ``casadi.external``; cached per process by the sources and the compiler call."""
    key = hashlib.sha256(b"\0".join([name.encode(), compiler.encode(), *(a.encode() for a in link),
                                     *(part for text, f in sources for part in (text.encode(), " ".join(f).encode()))])).hexdigest()
    if key in _COMPILED:  # the same code (the data are parameters: any controller of the same structure)
        return _COMPILED[key]
    includes = tuple(a for a in link if a.startswith(("-I", "-D")))
    folder = Path(tempfile.mkdtemp(prefix="pikempc_cc_"))
    try:
        objects = []
        for i, (text, flags) in enumerate(sources):
            c_file, obj = folder / f"{name}_{i}.c", folder / f"{name}_{i}.o"
            c_file.write_text(text)
            _run([compiler, "-c", "-fPIC", *flags, *includes, str(c_file), "-o", str(obj)])
            objects.append(str(obj))
        library = folder / f"lib{name}.so"
        _run([compiler, "-shared", "-fPIC", *objects, *(a for a in link if a not in includes), "-o", str(library), "-lm"])
        loaded = ca.external(name, str(library))
    finally:  # the loaded library stays mapped after its file is removed
        shutil.rmtree(folder, ignore_errors=True)
    if len(_COMPILED) >= COMPILED_CACHE_SIZE:
        _COMPILED.pop(next(iter(_COMPILED)))
    _COMPILED[key] = loaded
    return loaded


def _run(cmd: list[str]) -> None:
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SolverError(f"compile: {' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip()[:2000]}")


#: Inputs and outputs of :func:`rti_step_function`: the nlpsol names.
RTI_INPUTS = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_g0")
RTI_OUTPUTS = ("x", "lam_x", "lam_g")


def rti_step_function(transcription: Transcription, *, iterations: int, qpsol: str = "qrqp",
                      qpsol_options: dict[str, Any] | None = None, convexify_margin: float = 1e-7, hessian: str = "exact",
                      reuse_hessian: bool = False, name: str = "rti_step", compiler: str | None = None,
                      ) -> tuple[ca.Function, tuple[tuple[str, tuple[str, ...]], ...]]:
    """``iterations`` real-time-iteration QPs from ``(x0, lam_g0)`` as one MX Function, and the C
    sources it needs besides its own generated code (compiled with :func:`compile_function`).

    Each iteration is the QP of :class:`~pikempc.mpc.rti.RealTimeIteration` (the same Hessian
    blocks, eigenvalues clipped at ``convexify_margin``; with ``reuse_hessian`` the first QP's
    Hessian for all of them) and the full step. With a ``compiler`` the Gaussian-kernel part of the
    QP data is the C of :func:`compiled_qp_data` where the mean has that form
    (then its source is among the returned ones). Inputs
    :data:`RTI_INPUTS`, outputs :data:`RTI_OUTPUTS` (flat columns in the transcription's order).
    A failed QP makes the call raise (``RuntimeError``), compiled or not.
    """
    backend = qp_backend(qpsol)
    if not backend.codegen or backend.stagewise:
        raise ValidationError(f"qpsol: {qpsol!r} cannot be code-generated in this form; use 'qrqp' or 'daqp'")
    rti = RealTimeIteration(transcription, backend, qp_options={**(qpsol_options or {}), "error_on_fail": True},
                            convexify_margin=convexify_margin, hessian=hessian)
    fast = None if compiler is None else compiled_qp_data(rti, compiler)
    data, first_order, sources = (rti.data, rti.first_order, ()) if fast is None else fast
    tr = transcription
    args = {"x0": ca.MX.sym("x0", tr.n_w), "p": ca.MX.sym("p", tr.n_p), "lbx": ca.MX.sym("lbx", tr.n_w), "ubx": ca.MX.sym("ubx", tr.n_w),
            "lbg": ca.MX.sym("lbg", tr.n_g), "ubg": ca.MX.sym("ubg", tr.n_g), "lam_g0": ca.MX.sym("lam_g0", tr.n_g)}
    w, lam, lam_x = args["x0"], args["lam_g0"], ca.MX.zeros(tr.n_w)
    for i in range(iterations):
        if i == 0 or not reuse_hessian:
            H, grad, A, g = data(w, args["p"], lam)
            H = clip_diagonal_blocks(H, rti.blocks, rti.margin)
        else:
            grad, A, g = first_order(w, args["p"])
        sol = rti.solver(h=H, g=grad, a=A, lba=args["lbg"] - g, uba=args["ubg"] - g, lbx=args["lbx"] - w, ubx=args["ubx"] - w)
        w, lam, lam_x = w + sol["x"], sol["lam_a"], sol["lam_x"]
    return ca.Function(name, [args[k] for k in RTI_INPUTS], [w, lam_x, lam], list(RTI_INPUTS), list(RTI_OUTPUTS)), sources


def compiled_qp_data(rti: Any, compiler: str) -> tuple[ca.Function, ca.Function, tuple[tuple[str, tuple[str, ...]], ...]] | None:
    """The RTI's QP data functions with the kernel part in C: ``(data, first_order, sources)`` of
    the signatures of ``rti.data`` and ``rti.first_order`` and the C source to compile with them,
    or None when the transcription's mean is not of this form (then CasADi's derivatives are used).

    Checked against ``rti.data`` (CasADi's derivatives of the whole NLP) at a point of the
    transcription's data when built; a mismatch warns and returns None.
    """
    if rti.order is not None:
        return None
    stages = GaussianStages.of(rti.transcription)
    if stages is None:
        return None
    try:  # the machine's vector instructions, else (a compiler without -march=native) the plain flags
        sources = ((stages.source, STAGE_FLAGS),)
        kernel = compile_sources(stages.name, sources, compiler=compiler)
    except SolverError:
        sources = ((stages.source, COMPILE_FLAGS),)
        kernel = compile_sources(stages.name, sources, compiler=compiler)
    nlp, tr = rti.transcription.nlp, rti.transcription
    lam = ca.MX.sym("lam_g", tr.n_g)
    data = ca.Function("rti_qp_data", [nlp["x"], nlp["p"], lam], ca.cse(stages.qp_data(kernel, nlp, lam, rti.a_sparsity, rti.hessian)),
                       ["w", "p", "lam_g"], ["H", "grad_f", "A", "g"])
    first = ca.Function("rti_qp_first_order", [nlp["x"], nlp["p"]], ca.cse(stages.qp_data(kernel, nlp, lam, rti.a_sparsity, None)),
                        ["w", "p"], ["grad_f", "A", "g"])
    if not stages.check(data, rti.data):
        warnings.warn("the closed-form kernel derivatives do not match CasADi's on this problem; using CasADi's", RuntimeWarning, stacklevel=3)
        return None
    return data, first, sources


def resolve_compiler(compile: Any) -> str | None:
    """The compiler path for ``MPCController(compile=...)``: None for False; for True the compiler
    or a :class:`~pikempc.SolverError`; for ``"auto"`` the compiler or, without one, None and a
    warning (None without a warning when ``$PIKEMPC_COMPILE`` is ``0``, :data:`COMPILE_ENV`)."""
    if compile is False or compile is None:
        return None
    if compile is not True and compile != "auto":
        raise ValidationError(f"compile: expected True, False or 'auto', got {compile!r}")
    if compile == "auto" and os.environ.get(COMPILE_ENV, "").strip() == "0":
        return None
    path = find_compiler()
    if path is not None:
        return path
    where = f"${COMPILER_ENV}={os.environ[COMPILER_ENV]!r}" if os.environ.get(COMPILER_ENV) else "gcc or cc on PATH"
    if compile is True:
        raise SolverError(f"compile=True: no C compiler found ({where}); install one, set ${COMPILER_ENV} to its path, or use compile=False")
    warnings.warn(f"compile='auto': no C compiler found ({where}); the controller runs uncompiled", RuntimeWarning, stacklevel=3)
    return None


#: Inputs and outputs of the generated step, in order (sizes in :func:`write_c`'s header).
STEP_INPUTS = ("x", "reference", "weights", "u_prev", "has_prev", "w0", "lam_x0", "lam_g0")
STEP_OUTPUTS = ("u", "w", "lam_x", "lam_g", "cost")


def _solve_function(backend: NLPBackend, tr: Transcription, options: dict[str, Any], name: str) -> ca.Function:
    """A full ``nlpsol`` solve of a code-generatable backend as an MX Function of the nlpsol's inputs."""
    solver = backend.build(name + "_nlp", tr.nlp, backend.options("mpc", {**options, "error_on_fail": False}))
    names = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0")
    syms = {k: ca.MX.sym(k, solver.sparsity_in(k)) for k in names}
    out = solver(**syms)
    return ca.Function(name, [syms[k] for k in names], [out["x"], out["lam_x"], out["lam_g"]], list(names), list(RTI_OUTPUTS))


def _wrap(tr: Transcription, inner: ca.Function, name: str) -> ca.Function:
    """The step of :data:`STEP_INPUTS` -> :data:`STEP_OUTPUTS` around ``inner`` (the solve from ``w0``)."""
    pb = tr.problem
    sym = {k: ca.MX.sym(k, n) for k, n in zip(STEP_INPUTS, _sizes(tr))}
    prev = sym["has_prev"] > 0.5
    # the embedding's data (parameters of the NLP, refilled by updates) baked in as constants
    p = ca.vertcat(sym["x"], sym["reference"], sym["weights"], *([sym["u_prev"], sym["has_prev"]] if tr.n_change else []), ca.DM(tr.data_values))
    lbg, ubg = ca.MX(ca.DM(tr.lbg)), ca.MX(ca.DM(tr.ubg))
    low = high = None
    if tr.rate_first_index is not None:
        rate, rows = ca.DM(pb.input_rate), tr.rate_first_index
        unbounded = ca.DM(np.full(tr.n_u, np.inf))
        low, high = ca.if_else(prev, sym["u_prev"] - rate, -unbounded), ca.if_else(prev, sym["u_prev"] + rate, unbounded)
        lbg = ca.vertcat(lbg[: rows.start], low, lbg[rows.stop :])
        ubg = ca.vertcat(ubg[: rows.start], high, ubg[rows.stop :])
    args = {"x0": sym["w0"], "p": p, "lbx": ca.DM(tr.lbw), "ubx": ca.DM(tr.ubw), "lbg": lbg, "ubg": ubg, "lam_x0": sym["lam_x0"], "lam_g0": sym["lam_g0"]}
    out = inner.call({k: args[k] for k in inner.name_in()})
    w, lam_x, lam_g = out["x"], out["lam_x"], out["lam_g"]
    u = w[: tr.n_u]
    if pb.input_box is not None:
        u = ca.fmin(ca.fmax(u, ca.DM(pb.input_box.low)), ca.DM(pb.input_box.high))
    if low is not None:
        u = ca.fmin(ca.fmax(u, low), high)
    cost = tr.objective(w, p)
    return ca.Function(name, [sym[k] for k in STEP_INPUTS], [u, w, lam_x, lam_g, cost], list(STEP_INPUTS), list(STEP_OUTPUTS))


def _sizes(tr: Transcription) -> tuple[int, ...]:
    return (tr.n_x, tr.H * tr.n_r, tr.n_weights, tr.n_u, 1, tr.n_w, tr.n_w, tr.n_g)


def write_c(controller: "MPCController", directory: Any, name: str = "mpc_step") -> dict[str, Path]:
    """:meth:`pikempc.MPCController.generate_c` (see there)."""
    if not name.isidentifier():
        raise ValidationError(f"name: expected a C identifier, got {name!r}")
    tr = controller.transcription
    if tr.symbolic != "MX":
        tr = Transcription(controller.problem, symbolic="MX")
    backend, options = mpc_backend(controller.solver), dict(controller._solver_options)
    functions, extra = [], ()
    if isinstance(backend, RTIScheme):
        engine = controller._engine
        qp = {k: options[k] for k in ("qpsol", "qpsol_options", "convexify_margin", "hessian") if k in options}
        if qp_backend(str(qp.get("qpsol", backend.qpsol))).link:  # self-contained C: CasADi's own QP solver
            qp["qpsol"] = "qrqp"
            qp.pop("qpsol_options", None)
        step, extra = rti_step_function(tr, iterations=engine.iterations, reuse_hessian=engine.reuse_hessian, compiler=find_compiler(), **qp)
        functions.append(_wrap(tr, step, name))
        full = generated_nlp_backend()  # the cold start: a full SQP solve (IPOPT cannot be generated)
        functions.append(_wrap(tr, _solve_function(full, tr, {}, name + "_solve_inner"), name + "_solve"))
        what = f"{engine.iterations} real-time-iteration QPs (qrqp) from w0 and lam_g0 (lam_x0 unused)" + (
            "; the Gaussian-kernel part of their data by the loops at the end of the source" if extra else "")
    elif isinstance(backend, NLPBackend) and backend.codegen:
        functions.append(_wrap(tr, _solve_function(backend, tr, options, name + "_inner"), name))
        what = f"a full {backend.name} solve (qrqp QPs) from w0, lam_x0, lam_g0"
    else:
        raise ValidationError(
            f"generate_c: solver {controller.solver!r} cannot be code-generated (it calls its own library); CasADi generates "
            "the real-time iteration on qrqp and sqpmethod: use MPCController(problem, solver='rti') or solver='sqpmethod'"
        )
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for f in functions:
        gen.add(f)
    gen.generate(str(folder) + os.sep)
    source = folder / f"{name}.c"
    if extra:  # the external functions the step calls, appended: still one self-contained source
        source.write_text(source.read_text() + "".join("\n" + text for text, _ in extra))
    header = folder / f"{name}.h"
    header.write_text(_header_comment(tr, functions, what) + header.read_text())
    return {"source": source, "header": header}


def _header_comment(tr: Transcription, functions: list[ca.Function], what: str) -> str:
    pb = tr.problem
    sizes = dict(zip(STEP_INPUTS, _sizes(tr)))
    lines = [
        f"One MPC step of pikempc ({type(pb.model).__name__}, horizon H = {tr.H}, {tr.n_x} states, {tr.n_u} inputs), generated by",
        "MPCController.generate_c: self-contained C (link with -lm), the model's data baked in as constants.",
        f"Functions: {', '.join(f.name() for f in functions)}. {functions[0].name()}: {what}."
        + (f" {functions[1].name()}: a full {generated_nlp_backend().name} solve (qrqp QPs), for a cold start." if len(functions) > 1 else ""),
        "Call through the CasADi C API below: <f>_work() gives the sizes of arg, res, iw, w; arg[i] points to input i,",
        "res[i] to output i (dense column vectors of doubles).",
        "Inputs:",
        f"  0 x         [{sizes['x']}]  measured state x_0",
        f"  1 reference [{sizes['reference']}]  the H reference rows r_0..r_(H-1) ({tr.n_r} each), row after row",
        f"  2 weights   [{sizes['weights']}]  first-step sample weights (paper form; 0 entries otherwise)",
        f"  3 u_prev    [{sizes['u_prev']}]  the previous input (rate limit, input-change penalty)",
        "  4 has_prev  [1]  1 when u_prev is valid, 0 on the first step of a run",
        f"  5 w0        [{sizes['w0']}]  initial guess [vec(U) (u_0..u_(H-1)), vec(X) (x_1..x_H), slacks]",
        f"  6 lam_x0    [{sizes['lam_x0']}]  initial bound multipliers",
        f"  7 lam_g0    [{sizes['lam_g0']}]  initial constraint multipliers",
        "Outputs:",
        f"  0 u     [{tr.n_u}]  the input to apply (u_0 clipped to the input box and rate limit)",
        f"  1 w     [{tr.n_w}]  the plan (layout of w0); shift it by one step for the next guess",
        f"  2 lam_x [{tr.n_w}]  bound multipliers;  3 lam_g [{tr.n_g}]  constraint multipliers",
        "  4 cost  [1]  the plan's objective",
        "The return value is nonzero when a QP fails (then fall back, e.g. to the shifted previous plan).",
    ]
    return "/*\n" + "\n".join(" * " + line for line in lines) + "\n */\n"


def step_arguments(controller: "MPCController", x: Any, t: int = 0, reference: Any = None) -> dict[str, np.ndarray]:
    """The generated step's inputs for the controller's next :meth:`~pikempc.MPCController.step` (see there)."""
    c, tr = controller, controller.transcription
    x = np.asarray(x, dtype=np.float64).ravel()
    ref = c.problem.reference_window(int(t), reference).reshape(tr.H, tr.n_r)
    weights = tr.padded_weights(None if c.embedded_cost is None or not tr.n_weights else c.embedded_cost.weights_at(ref[0]))
    U, X, S = c._guess(x)
    lam_x, lam_g = c._duals if c._duals is not None else (np.zeros(tr.n_w), np.zeros(tr.n_g))
    u_prev = np.zeros(tr.n_u) if c._u_prev is None else c._u_prev
    return {"x": x, "reference": ref.ravel(), "weights": np.asarray(weights, dtype=float), "u_prev": u_prev,
            "has_prev": np.array([0.0 if c._u_prev is None else 1.0]), "w0": tr.pack(U, X, S), "lam_x0": lam_x, "lam_g0": lam_g}
