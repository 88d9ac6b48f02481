"""
Speed benchmarks
================

.. note::

   The benchmarks are **not run when the documentation is built**; they print tables (and, with
   ``--out DIR``, write them as JSON). Run them on a quiet machine: other processes on the cores
   inflate the times.

* ``examples/benchmark_embedding.py``: the fit against a bare Cholesky factorisation, per-point
  queries and the leave-one-out selection, for M up to 5000 (``--quick``: M = 200 and 500).
* ``examples/benchmark_control.py``: the action-set step (argmin and LP, both forms, with the
  fallback), whole closed-loop runs including the fit, continuous inputs
  (``benchmark_control.json``).
* ``examples/benchmark_mpc.py``: the H = 10 MPC step time per solver (IPOPT, fatrop, sqpmethod,
  the real-time iteration with one to three QPs, on daqp, qrqp and HPIPM, compiled or not, with
  IPOPT or QP cold starts, with the exact or the Gauss-Newton Hessian), with the tracking error of
  each beside the prior's and the oracle's (``benchmark_mpc.json``; ``--grid``: M in {500, 2000}
  x H in {5, 10, 20} and a figure).
* ``examples/benchmark_f16.py``: batched F-16 closed-loop simulation, 500 × 1500 steps
  (``--quick``: 50 × 300; ``benchmark_f16.json``).
* ``examples/benchmark_updates.py``: the MPC's and the continuous controller's step before and
  right after an online update of their embedding (``benchmark_updates.json``; no quick mode,
  about half a minute).

**Run** from the repository root::

    .venv/bin/python examples/benchmark_embedding.py --quick --out out
    .venv/bin/python examples/benchmark_control.py --quick --out out
    .venv/bin/python examples/benchmark_mpc.py --quick --out out
    .venv/bin/python examples/benchmark_f16.py --quick --out out

**Measured** (quiet 2-core machine, from the README): fit at M = 5000 in 0.6 s against 0.65 s
for a bare ``cho_factor``; action-set step 0.12 ms (M = 500, P = 210); continuous-input step
2.6 ms (IPOPT) or 1.0 ms (``sqpmethod``); MPC step (H = 10, M = 500) 19 ms with IPOPT on the SX
NLP the controllers built before, on MX 7.7 ms with IPOPT and 0.97 ms with the default, compiled
RTI (5.4 ms uncompiled); 1000
F-16 closed-loop trajectories of 1500 steps in 6.5 s.
"""

# The same from Python (from the repository root).
import subprocess
import sys

for script in ["benchmark_embedding", "benchmark_control", "benchmark_mpc", "benchmark_f16"]:
    subprocess.run([sys.executable, f"examples/{script}.py", "--quick", "--out", "out"], check=True)
