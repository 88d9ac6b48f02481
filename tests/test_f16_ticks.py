"""Schedule of the GCAS mode logic in the batched simulator (:func:`tick_schedule`), checked against
the ticks written out by hand: the autopilot's clock is k / 30 s, accumulated from t = 0."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
import pikempc.models.f16 as f16
from pikempc.models.f16 import tick_schedule


def test_step_aligned_ticks_land_on_the_next_step():
    segs = tick_schedule(0.01, 12, 1 / 30, "step")
    # ticks 0, 1/30, 2/30, 3/30 s -> steps 0, 4, 7, 10 (0.1 s is a step to 1e-9)
    assert [s.events for s in segs[:-1]] == [(0.0,), (0.04,), (0.07,), (0.1,)]
    assert [list(s.grid) for s in segs[:-1]] == [[1, 2, 3, 4], [5, 6, 7], [8, 9, 10], [11, 12]]
    assert all(np.all(s.h == 0.01) for s in segs[:-1]) and segs[-1].h.size == 0


def test_exact_ticks_split_the_steps():
    segs = tick_schedule(0.01, 12, 1 / 30, "exact")
    events = [e for s in segs for e in s.events]
    np.testing.assert_allclose(events, [0, 1 / 30, 2 / 30, 3 / 30], atol=1e-15)
    np.testing.assert_allclose(segs[0].h, [0.01, 0.01, 0.01, 1 / 300], atol=1e-15)
    np.testing.assert_allclose(segs[1].h, [2 / 300, 0.01, 0.01, 2 / 300], atol=1e-15)
    assert list(segs[0].grid) == [1, 2, 3, -1] and list(segs[2].grid) == [7, 8, 9, 10]
    total = np.concatenate([s.h for s in segs])
    assert total.sum() == pytest.approx(0.12, abs=1e-14)
    assert np.all(np.diff(np.concatenate([s.t_end for s in segs])) > 0)


def test_exact_batch_equals_single_runs_and_grid_records():
    sim = f16.ClosedLoopSimulator(dt=0.01, mode_ticks="exact")
    x0 = f16.sample_initial_conditions(2, 3)
    batch = sim.simulate(x0, 120, record_every=3)
    np.testing.assert_allclose(batch.t, 0.03 * np.arange(41), atol=1e-12)
    for i in range(2):
        single = sim.simulate(x0[i:i + 1], 120, record_every=3)
        np.testing.assert_array_equal(batch.states[i], single.states[0])
        assert batch.mode_switches[i] == single.mode_switches[0]
    # every switch is at a tick k / 30 s
    times = np.array([t for sw in batch.mode_switches for t, _, _ in sw])
    assert times.size and np.allclose(times * 30, np.round(times * 30), atol=1e-9)


def test_mode_ticks_bad_input():
    with pytest.raises(pk.ValidationError, match=r"mode_ticks: expected one of \('step', 'exact'\), got 'tick'"):
        f16.ClosedLoopSimulator(mode_ticks="tick", compile=False)
    with pytest.raises(pk.ValidationError, match="mode_period: expected a positive number"):
        f16.ClosedLoopSimulator(mode_period=0.0, compile=False)
    with pytest.raises(pk.ValidationError, match="mode_ticks: expected one of"):
        tick_schedule(0.01, 10, 1 / 30, "exactly")
