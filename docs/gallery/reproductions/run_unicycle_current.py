"""
Tracking in a current the prior does not know
=============================================

.. note::

   This reproduction is **not run when the documentation is built** (it takes from under a
   minute in its ``--quick`` mode to many minutes); run it yourself as shown below.

PAPER.md 5.3 with a uniform −0.5 m/s current along x1 that the prior does not know, and a slowed target inside the data region: here the prior's error matters. PIKE selects λ and both length scales by leave-one-out; action set, continuous inputs and an H = 10 MPC, in both forms.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/unicycle_current.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/unicycle_current.py --out out          # the full study

``--quick``: two seeds, the M = 5000 and the MPC runs on the first seed only; ``--seeds K`` sets the number of seeds (default 5).

**Writes** into ``--out``:

* ``unicycle_current.json``: E per method and seed
* ``unicycle_current.png``: the trajectories

**Measured** (full run, seed 0, from the README's "Measured results"): E over 60 steps, 5 seeds, median [min, max]: PIKE residual form 0.013 [0.012, 0.028], paper form 0.13 [0.12, 1.10]; the prior alone 0.122 [0.109, 0.133]; the oracle 0.014; every data-driven run at least 23× worse than PIKE on every seed.
"""

# The same from Python: run the script of examples/ (from the repository root).
import os
import subprocess
import sys

subprocess.run([sys.executable, "examples/unicycle_current.py", "--out", "out", "--quick"], check=True, env=dict(os.environ, MPLBACKEND="Agg"))

# %%
# The script, ``examples/unicycle_current.py``:
#
# .. literalinclude:: ../../../examples/unicycle_current.py
#    :language: python
