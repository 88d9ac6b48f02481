"""Validation against the independent AeroBench reference trajectories (copied from ``../shared/data/f16/reference`` into ``tests/data/f16_reference``).

Integrators used here:

- open loop: scipy ``solve_ivp`` DOP853 at rtol = atol = 1e-12 on :func:`pikempc.models.f16.plant_function`;
- closed loop: :func:`pikempc.models.f16.simulate_accurate`, scipy DOP853 at rtol = atol = 1e-11, restarted
  at every 1/30 s sample (accumulated sample times) with the GCAS mode logic evaluated there;
- the production batched simulator, fixed-step RK4 with dt = 1/300 s (ten steps per autopilot
  sample), is checked with a looser bound (RK4 loses order where the saturations switch);
- at the production step dt = 0.01 both schedules of its mode logic are reported: step-aligned
  (``mode_ticks="step"``, the default) and exact 1/30 s ticks (``mode_ticks="exact"``).

Errors are normalised per state by its range over the reference run, with the range floored at 1e-3
so that states that stay constant up to round-off (e.g. beta in the trim run) are compared to 1e-9
absolute.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pikempc.models.f16 as f16

REF = Path(__file__).resolve().parent / "data" / "f16_reference"  # a copy of ../shared/data/f16/reference
pytestmark = pytest.mark.skipif(not (REF / "manifest.json").exists(), reason="reference trajectories not available")
CLOSED = ["ref_b_gcas_example.csv", "ref_b2_gcas_arch2018.csv", "ref_c1_gcas_box.csv", "ref_c2_gcas_box.csv",
          "ref_c3_gcas_box.csv"]


def _load(name):
    man = json.loads((REF / "manifest.json").read_text())["runs"][name]
    with open(REF / name) as fh:
        header = fh.readline().strip().split(",")
    cols = [c for c in header if c != "mode"]
    num = np.loadtxt(REF / name, delimiter=",", skiprows=1, usecols=range(len(cols)))
    modes = None
    if "mode" in header:
        modes = np.loadtxt(REF / name, delimiter=",", skiprows=1, usecols=[header.index("mode")], dtype=str)
    return man, dict(zip(cols, num.T)), modes


def _normalised_error(got, ref):
    rng = np.maximum(ref.max(axis=0) - ref.min(axis=0), 1e-3)
    return np.max(np.abs(got - ref) / rng, axis=0)


@pytest.mark.parametrize("name", ["ref_a_openloop_trim.csv", "ref_a2_openloop_excited.csv"])
def test_open_loop_matches_reference(name):
    man, ref, _ = _load(name)
    f, p, u = f16.plant_function(), f16.plant_parameters(), np.asarray(man["u_fixed"])
    t = ref["t"]
    sol = solve_ivp(lambda _t, x: np.asarray(f(0.0, x, u, p).full()).ravel(), (0, t[-1]), man["x0"],
                    method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t)
    states = np.column_stack([ref[s] for s in f16.STATE_NAMES])
    assert np.max(_normalised_error(sol.y.T, states)) <= 1e-6
    nz = [float(f16.outputs_function()(0, x, u, p)[0]) for x in sol.y.T[::10]]
    np.testing.assert_allclose(nz, ref["Nz"][::10], atol=1e-7)


@pytest.mark.parametrize("name", CLOSED)
def test_closed_loop_gcas_matches_reference(name):
    man, ref, modes = _load(name)
    res = f16.simulate_accurate(man["x0_13"], man["tmax_s"], init_mode=man["init_mode"])
    cols = list(f16.STATE_NAMES) + ["int_e_Nz", "int_e_ps", "int_e_Ny_r"]
    states = np.column_stack([ref[c] for c in cols])
    assert res.states.shape[1] == states.shape[0] == man["n_samples"]
    np.testing.assert_allclose(res.t, ref["t"], atol=1e-12)
    assert np.max(_normalised_error(res.states[0], states)) <= 1e-6
    # mode sequence and switch times
    want = man["mode_switches_[t,from,to]"]
    got = res.mode_switches[0]
    assert [(a, b) for _, a, b in got] == [(a, b) for _, a, b in want]
    np.testing.assert_allclose([t for t, _, _ in got], [t for t, _, _ in want], atol=1e-6)
    assert [f16.MODES[m] for m in res.modes[0]] == list(modes)
    # applied inputs, autopilot output and controller signals along the run
    sig = f16.ClosedLoopSimulator(compile=False).signals(res)
    for k, c in enumerate(["throttle", "elevator_deg", "aileron_deg", "rudder_deg"]):
        assert np.max(np.abs(sig["u"][0, :, k] - ref[c])) <= 1e-6 * max(np.ptp(ref[c]), 1.0)
    for k, c in enumerate(["Nz", "ps", "Ny_r"]):
        assert np.max(np.abs(sig["signals"][0, :, k] - ref[c])) <= 1e-6 * max(np.ptp(ref[c]), 1.0)
    np.testing.assert_allclose(sig["u_ref"][0, :, 1], ref["ps_ref"], atol=1e-6 * max(np.ptp(ref["ps_ref"]), 1.0))


def test_batched_rk4_matches_reference_and_switch_times():
    """All five closed-loop runs in one batch (RK4, dt = 1/300 s): same switches, error <= 2e-4."""
    runs = [_load(n) for n in CLOSED]
    sim = f16.ClosedLoopSimulator(dt=1 / 300, n_threads=1)
    init = {m["init_mode"] for m, _, _ in runs}
    for mode in init:
        sel = [r for r in runs if r[0]["init_mode"] == mode]
        x0 = np.array([m["x0_13"] for m, _, _ in sel])
        n_steps = max(m["n_samples"] - 1 for m, _, _ in sel) * 10
        res = sim.simulate(x0, n_steps, init_mode=mode, record_every=10)
        assert np.all(res.valid)
        for i, (man, ref, _) in enumerate(sel):
            n = man["n_samples"]
            cols = list(f16.STATE_NAMES) + ["int_e_Nz", "int_e_ps", "int_e_Ny_r"]
            states = np.column_stack([ref[c] for c in cols])
            assert np.max(_normalised_error(res.states[i, :n], states)) <= 2e-4
            want = man["mode_switches_[t,from,to]"]
            np.testing.assert_allclose([t for t, _, _ in res.mode_switches[i]], [t for t, _, _ in want], atol=1e-6)


def _errors_at_dt(sim, dt):
    """Max normalised state error per closed-loop run (at the reference samples on the step grid)
    and the largest mode-switch time error, for the batched simulator ``sim``."""
    cols = list(f16.STATE_NAMES) + ["int_e_Nz", "int_e_ps", "int_e_Ny_r"]
    errs, switch_errs = [], []
    for name in CLOSED:
        man, ref, _ = _load(name)
        states = np.column_stack([ref[c] for c in cols])
        j = np.round(ref["t"] / dt).astype(int)
        on = np.abs(j * dt - ref["t"]) < 1e-9  # every third sample at dt = 0.01
        res = sim.simulate([man["x0_13"]], int(j[-1]), init_mode=man["init_mode"])
        errs.append(np.max(_normalised_error(res.states[0, j[on]], states[on])))
        want = man["mode_switches_[t,from,to]"]
        assert [(a, b) for _, a, b in res.mode_switches[0]] == [(a, b) for _, a, b in want]
        switch_errs.append(max(abs(g[0] - w[0]) for g, w in zip(res.mode_switches[0], want)))
    return np.array(errs), max(switch_errs)


def test_exact_mode_ticks_beat_step_aligned_at_dt_001():
    """At dt = 0.01 the step-aligned mode logic (``mode_ticks="step"``, the default) runs at 0.04,
    0.07, 0.10 s ... instead of the ticks 1/30, 2/30, 3/30 s: switches move by up to a whole tick.

    Measured (max normalised state error per run b, b2, c1, c2, c3; largest switch-time error):
    step  [0.0215, 0.0973, 0.0106, 0.00015, 0.100], 0.0333 s;
    exact [4e-5, 6e-5, 4e-5, 1.6e-4, 4e-5], 3.3e-7 s (the manifest's 6-decimal rounding).
    In run c2 every switch is at a multiple of 0.1 s, where both agree; there the split steps cost
    a little RK4 accuracy (1.64e-4 against 1.52e-4), so only the maximum over the runs is compared.
    """
    step, step_switch = _errors_at_dt(f16.ClosedLoopSimulator(dt=0.01, mode_ticks="step"), 0.01)
    exact, exact_switch = _errors_at_dt(f16.ClosedLoopSimulator(dt=0.01, mode_ticks="exact"), 0.01)
    print(f"\nmax normalised error at dt = 0.01: step {np.round(step, 5)} (switches off by up to "
          f"{step_switch:.4f} s), exact {np.round(exact, 5)} (switches off by up to {exact_switch:.1e} s)")
    assert exact.max() < step.max() and np.all(exact <= np.maximum(step, 2e-4))
    assert exact.max() <= 5e-4 and exact_switch <= 1e-6
    assert step.max() > 1e-2 and step_switch > 1e-2  # the timing error the exact ticks remove
