"""Compiled controllers and generated C (issue 12, item 2): ``compile=True`` gives the uncompiled
controller's steps, a missing compiler is a clear error (``compile=True``) or a warning and an
uncompiled controller (``compile="auto"``), and the C written by ``generate_c`` compiles with the
system compiler into a stand-alone executable whose outputs match the Python controller's step
to 1e-8."""

from __future__ import annotations

import pickle
import shutil
import subprocess
import warnings

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.mpc import MPCController, MPCProblem
from pikempc.mpc.codegen import COMPILE_ENV, COMPILER_ENV, STEP_INPUTS, STEP_OUTPUTS, find_compiler

H = 5
needs_compiler = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path, monkeypatch):
    """CasADi's nlpsol JIT writes its temporary C and library into the working directory (removed when the solver goes)."""
    monkeypatch.chdir(tmp_path)


def _stage(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


@pytest.fixture(scope="module")
def problem():
    """The unicycle with a small PIKE embedding (M = 30), H = 5, a box and a rate limit."""
    data = uc.sample_data(30, rng=3)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)
    return MPCProblem(emb, horizon=H, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX, input_rate=[1.0, 15.0])


def _run(controller, n=6):
    return pk.simulate(uc.true_model(), controller, uc.X0, n, reference=uc.target(n + H), disturbance=uc.disturbance, rng=7)


def test_compile_true_without_a_compiler_is_a_clear_error(problem, monkeypatch):
    monkeypatch.setenv(COMPILER_ENV, "/nonexistent/cc")
    with pytest.raises(pk.SolverError, match="compile=True: no C compiler found.*PIKEMPC_CC"):
        MPCController(problem, compile=True)


def test_compile_auto_without_a_compiler_warns_and_runs_uncompiled(problem, monkeypatch):
    monkeypatch.delenv(COMPILE_ENV, raising=False)  # (the suite's conftest sets it to 0)
    monkeypatch.setenv(COMPILER_ENV, "/nonexistent/cc")
    with pytest.warns(RuntimeWarning, match="no C compiler found.*runs uncompiled"):
        ctrl = MPCController(problem, solver="rti", compile="auto")
    assert ctrl.compiler is None and ctrl.transcription.symbolic == "MX"
    assert ctrl.step(uc.X0, 0, uc.target(H)).info.status == "optimal"


@needs_compiler
def test_the_default_compiles_once_per_structure_unless_disabled(problem, monkeypatch):
    monkeypatch.delenv(COMPILE_ENV, raising=False)
    first = MPCController(problem, solver="rti")
    assert first.compiler is not None and first._engine.compiled is not None
    again = MPCController(problem, solver="rti")  # the same structure: the compiled code of the first
    assert again._engine.compiled.function is first._engine.compiled.function
    assert MPCController(problem, solver="ipopt").compiler is None  # "auto" compiles the RTI only
    monkeypatch.setenv(COMPILE_ENV, "0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert MPCController(problem, solver="rti").compiler is None
    assert MPCController(problem, solver="rti", compile=True).compiler is not None  # explicit: compiles


def test_compile_rejects_other_values(problem):
    with pytest.raises(pk.ValidationError, match="compile: expected True, False or 'auto'"):
        MPCController(problem, compile="yes")


@needs_compiler
@pytest.mark.parametrize("solver, options", [("rti", None), ("rti", {"qpsol": "qrqp"}), ("sqpmethod", None)])
def test_compiled_controller_takes_the_uncompiled_steps(problem, solver, options):
    # (with reuse_hessian=True qrqp fails on a QP of this rate-limited problem where NumPy's and
    # CasADi's eigenvalue clipping round differently: its cold start then falls back only uncompiled)
    plain = _run(MPCController(problem, solver=solver, solver_options=options))
    ctrl = MPCController(problem, solver=solver, solver_options=options, compile=True)
    assert ctrl.compiler is not None and ctrl.transcription.symbolic == "MX"
    compiled = _run(ctrl)
    # the same steps fail (or fall back to IPOPT: a QP that qrqp fails on), compiled or not
    np.testing.assert_array_equal(compiled.fallback, plain.fallback)
    assert [i.details["solver_fallback"] for i in compiled.infos] == [i.details["solver_fallback"] for i in plain.infos]
    np.testing.assert_allclose(compiled.inputs, plain.inputs, atol=1e-6)
    if solver == "rti":  # a copy (compiled again, or from the cache: the library is not pickled) takes the same steps
        again = _run(pickle.loads(pickle.dumps(ctrl)))
        assert again.states.shape == compiled.states.shape
        np.testing.assert_allclose(again.inputs, compiled.inputs, atol=1e-12)


@needs_compiler
def test_compiled_rti_reports_a_failed_qp_and_falls_back(problem):
    """An infeasible QP in the compiled step (x_1's position fixed out of reach of the bounded inputs) is a failure."""
    ctrl = MPCController(problem, solver="rti", compile=True)
    engine, tr = ctrl._engine, ctrl.transcription
    args = ctrl.c_step_inputs(uc.X0, 0, uc.target(H))
    p = tr.parameters(uc.X0, uc.target(H), None)
    lbw, ubw = tr.lbw.copy(), tr.ubw.copy()
    lbw[tr.x_index.start] = ubw[tr.x_index.start] = 5.0  # x_1's first coordinate 6 away from x_0's in one step
    out = engine._compiled_step(x0=args["w0"], p=p, lbx=lbw, ubx=ubw, lbg=tr.lbg, ubg=tr.ubg, lam_g0=args["lam_g0"])
    assert not out.success and "compiled QP failed" in out.status
    assert engine._compiled_step(x0=args["w0"], p=p, lbx=tr.lbw, ubx=tr.ubw, lbg=tr.lbg, ubg=tr.ubg, lam_g0=args["lam_g0"]).success


def _driver(folder, name):
    """A C program: reads each input's values from stdin, calls the step, prints the return code and the outputs."""
    code = f"""
#include <stdio.h>
#include <stdlib.h>
#include "{name}.h"
int main(void) {{
  casadi_int sz_arg, sz_res, sz_iw, sz_w, n, i, k;
  {name}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const casadi_real** arg = malloc(sizeof(casadi_real*) * (sz_arg + 1));
  casadi_real** res = malloc(sizeof(casadi_real*) * (sz_res + 1));
  casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw + 1));
  casadi_real* w = malloc(sizeof(casadi_real) * (sz_w + 1));
  casadi_int n_out[{len(STEP_OUTPUTS)}];
  for (i = 0; i < {name}_n_in(); ++i) {{
    if (scanf("%lld", (long long*) &n) != 1) return 2;
    casadi_real* v = malloc(sizeof(casadi_real) * (n + 1));
    for (k = 0; k < n; ++k) if (scanf("%lf", &v[k]) != 1) return 3;
    arg[i] = v;
  }}
  for (i = 0; i < {name}_n_out(); ++i) {{
    if (scanf("%lld", (long long*) &n) != 1) return 4;
    n_out[i] = n;
    res[i] = malloc(sizeof(casadi_real) * (n + 1));
  }}
  {name}_incref();
  int mem = {name}_checkout();
  int flag = {name}(arg, res, iw, w, mem);
  {name}_release(mem);
  {name}_decref();
  printf("%d\\n", flag);
  for (i = 0; i < {name}_n_out(); ++i) {{
    for (k = 0; k < n_out[i]; ++k) printf("%.17g ", res[i][k]);
    printf("\\n");
  }}
  return 0;
}}
"""
    (folder / "main.c").write_text(code)


def _build_executable(controller, folder, name="mpc_step"):
    paths = controller.generate_c(folder, name=name)
    assert paths["source"].exists() and paths["header"].exists()
    header = paths["header"].read_text()
    assert "Inputs:" in header and "Outputs:" in header and "has_prev" in header
    _driver(folder, name)
    exe = folder / "step"
    compiler = find_compiler()
    done = subprocess.run([compiler, "-O1", "-o", str(exe), str(folder / "main.c"), str(paths["source"]), "-lm"],
                          capture_output=True, text=True, cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    return exe


def _run_c(exe, inputs, controller, name="mpc_step"):
    tr = controller.transcription
    sizes = {"u": tr.n_u, "w": tr.n_w, "lam_x": tr.n_w, "lam_g": tr.n_g, "cost": 1}
    lines = []
    for key in STEP_INPUTS:
        v = np.asarray(inputs[key], dtype=float).ravel()
        lines.append(f"{v.size} " + " ".join(repr(float(a)) for a in v))
    lines += [str(sizes[k]) for k in STEP_OUTPUTS]
    done = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    rows = done.stdout.strip().splitlines()
    flag = int(rows[0])
    return flag, {k: np.array([float(a) for a in row.split()]) for k, row in zip(STEP_OUTPUTS, rows[1:])}


def test_generated_c_stays_self_contained_with_daqp(problem, tmp_path):
    """The default QP solver, daqp, links a library: the generated C uses qrqp, CasADi's own."""
    ctrl = MPCController(problem, solver="rti")
    assert ctrl._engine.iteration.qp.name == "daqp"
    source = ctrl.generate_c(tmp_path)["source"].read_text()
    assert "daqp" not in source and "qrqp" in source


@needs_compiler
@pytest.mark.parametrize("solver", ["sqpmethod", "rti"])
def test_generated_c_matches_the_python_step(problem, solver, tmp_path):
    """The stand-alone executable of the generated C, fed the inputs of the controller's next step,
    returns that step's input, plan and cost (cold and warm steps for sqpmethod; warm steps for RTI,
    whose cold steps are QPs from zero multipliers). The generated C solves its QPs with qrqp (CasADi's
    own, self-contained), so the controller does too here (the default daqp agrees with it to about 3e-8)."""
    ctrl = MPCController(problem, solver=solver, solver_options={"qpsol": "qrqp"} if solver == "rti" else None)
    exe = _build_executable(ctrl, tmp_path)
    plant, target = uc.true_model(), uc.target(20)
    x, rng = uc.X0.copy(), np.random.default_rng(1)
    compared = 0
    for t in range(5):
        window = target[t : t + H]
        inputs = ctrl.c_step_inputs(x, t, window)
        step = ctrl.step(x, t, window)
        assert step.info.status == "optimal"
        if solver == "sqpmethod" or t > 0:
            flag, out = _run_c(exe, inputs, ctrl)
            assert flag == 0
            np.testing.assert_allclose(out["u"], step.u, atol=1e-8, rtol=0)
            U, X = step.info.predicted_inputs, step.info.predicted_states[1:]
            np.testing.assert_allclose(out["w"][: U.size], U.ravel(), atol=1e-8, rtol=0)
            np.testing.assert_allclose(out["w"][U.size : U.size + X.size], X.ravel(), atol=1e-8, rtol=0)
            np.testing.assert_allclose(out["cost"][0], step.info.cost, atol=1e-8, rtol=1e-10)
            compared += 1
        x = plant(x, step.u)[0] + 0.02 * rng.standard_normal(3)
    assert compared >= 4


@needs_compiler
def test_generated_c_has_a_cold_start_for_rti(problem, tmp_path):
    """RTI's C has ``<name>_solve``: a full sqpmethod solve, whose cold first step reaches the IPOPT step (to the tolerances)."""
    ctrl = MPCController(problem, solver="rti")
    paths = ctrl.generate_c(tmp_path, name="ctrl")
    assert "ctrl_solve(const casadi_real** arg" in paths["header"].read_text()
    inputs = ctrl.c_step_inputs(uc.X0, 0, uc.target(H))
    step = ctrl.step(uc.X0, 0, uc.target(H))
    lib = tmp_path / "libctrl.so"
    done = subprocess.run([find_compiler(), "-shared", "-fPIC", "-O1", str(paths["source"]), "-o", str(lib), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    solve = ca.external("ctrl_solve", str(lib))
    out = solve(*[inputs[k] for k in STEP_INPUTS])
    np.testing.assert_allclose(np.asarray(out[0]).ravel(), step.u, atol=1e-4)


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_generate_c_refuses_solvers_that_cannot_be_generated(problem, solver, tmp_path):
    ctrl = MPCController(problem.__class__(problem.model, horizon=H, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX), solver=solver)
    with pytest.raises(pk.ValidationError, match="cannot be code-generated.*solver='rti'"):
        ctrl.generate_c(tmp_path)
    assert not any(tmp_path.iterdir())


def test_generate_c_rejects_a_name_that_is_not_a_c_identifier(problem, tmp_path):
    with pytest.raises(pk.ValidationError, match="C identifier"):
        MPCController(problem, solver="sqpmethod").generate_c(tmp_path, name="mpc-step")


def test_find_compiler_follows_the_setting(monkeypatch):
    monkeypatch.setenv(COMPILER_ENV, "/nonexistent/cc")
    assert find_compiler() is None
    if shutil.which("gcc"):
        monkeypatch.setenv(COMPILER_ENV, "gcc")
        assert find_compiler() == shutil.which("gcc")


@pytest.mark.parametrize("extra", ["soft_state", "hard_state", "chance", "change_penalty"])
def test_mx_transcription_equals_the_sx_one(problem, extra):
    """The NLP on MX (compiled controllers, generated C) has the SX NLP's layout, bounds, objective and constraints."""
    from pikempc.mpc import ChanceConstraint, Transcription, disk, state_box

    kw = {
        "soft_state": {"state_constraints": [state_box(None, [np.inf, 0.2, np.inf])]},
        "hard_state": {"state_constraints": [state_box(None, [np.inf, 0.2, np.inf], hard=True)]},
        "chance": {"chance_constraints": [ChanceConstraint(disk([0.0, 0.5], 0.3), delta=0.1, steps="all", soft=True)]},
        "change_penalty": {"input_change_penalty": [0.1, 0.01]},
    }[extra]
    pb = MPCProblem(problem.model, horizon=H, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX, input_rate=[1.0, 15.0], **kw)
    sx, mx = Transcription(pb), Transcription(pb, symbolic="MX")
    assert (sx.n_w, sx.n_g, sx.n_p) == (mx.n_w, mx.n_g, mx.n_p)
    for a, b in ((sx.lbw, mx.lbw), (sx.ubw, mx.ubw), (sx.lbg, mx.lbg), (sx.ubg, mx.ubg)):
        np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    for _ in range(3):
        w, p = rng.normal(size=sx.n_w), rng.normal(size=sx.n_p)
        if sx.n_change:
            p[-1] = 1.0
        np.testing.assert_allclose(mx.cost(w, p), sx.cost(w, p), rtol=1e-12)
        np.testing.assert_allclose(mx.constraints(w, p).full(), sx.constraints(w, p).full(), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="symbolic: expected 'SX' or 'MX'"):
        Transcription(pb, symbolic="DM")


@needs_compiler
def test_compiled_ipopt_with_an_exact_penalty_state_constraint(problem):
    """'auto' is IPOPT with a state constraint: compiled (JIT on the MX NLP), it takes the uncompiled steps and reports the same violation."""
    from pikempc.mpc import state_box

    pb = MPCProblem(problem.model, horizon=H, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX,
                    state_constraints=[state_box(None, [np.inf, 0.3, np.inf])])
    plain, compiled = _run(MPCController(pb), n=3), _run(MPCController(pb, compile=True), n=3)
    np.testing.assert_allclose(compiled.inputs, plain.inputs, atol=1e-6)
    np.testing.assert_allclose([i.details["state_violation"] for i in compiled.infos],
                               [i.details["state_violation"] for i in plain.infos], atol=1e-6)
