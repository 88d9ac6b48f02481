"""
Nonholonomic target tracking (PAPER.md 5.3)
===========================================

.. note::

   This reproduction is **not run when the documentation is built** (it takes from under a
   minute in its ``--quick`` mode to many minutes); run it yourself as shown below.

A unicycle tracks a moving target under an exponential disturbance its prior does not know, with the paper's 210-action controller: PIKE in both forms, the data-driven embedding (M = 500 and 5000), the prior alone, an oracle, PIKE with continuous inputs and PIKE with the library's defaults. Every run sees the same disturbance sequence per seed.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/unicycle_tracking.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/unicycle_tracking.py --out out          # the full study

``--quick``: two seeds, the M = 5000 runs on the first seed only (well under a minute).

**Writes** into ``--out``:

* ``unicycle_tracking.json``: every run's tracking error, per seed
* ``unicycle_tracking.png``: the trajectories

**Measured** (full run, seed 0, from the README's "Measured results"): Tracking error E over 60 steps, 5 seeds, median [min, max]: PIKE's action set 2.41 [2.25, 3.38] in the residual form against 7.87 [2.91, 24.6] in the paper form, continuous inputs 0.92 [0.74, 1.43]; the prior alone 2.6, the oracle 2.7; the data-driven controller fails outside its data region at any M (531 at M = 500).
"""

# The same from Python: run the script of examples/ (from the repository root).
import os
import subprocess
import sys

subprocess.run([sys.executable, "examples/unicycle_tracking.py", "--out", "out", "--quick"], check=True, env=dict(os.environ, MPLBACKEND="Agg"))

# %%
# The script, ``examples/unicycle_tracking.py``:
#
# .. literalinclude:: ../../../examples/unicycle_tracking.py
#    :language: python
