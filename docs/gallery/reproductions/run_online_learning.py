"""
Online learning in a current
============================

.. note::

   This reproduction is **not run when the documentation is built** (it takes from under a
   minute in its ``--quick`` mode to many minutes); run it yourself as shown below.

The vehicle of PAPER.md 5.3 in a head current the prior does not know, starting from the prior with no data and learning online (``simulate(..., learn=True)``) over 10 laps of its path, against the prior alone, the oracle and PIKE fitted offline on as many samples.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/online_learning.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/online_learning.py --out out          # the full study

**Writes** into ``--out``:

* ``online_learning.json``: tracking error per lap and run, per-step times of update + control and of refitting
* ``online_learning.png``: tracking error per lap

**Measured** (full run, seed 0, from the README's "Measured results"): PIKE online beats its prior on every lap and seed (0.25x the prior's error on lap 1, 0.10-0.16x after) and matches the oracle from lap 2 on (0.89-1.03x).
"""

# The same from Python: run the script of examples/ (from the repository root).
import os
import subprocess
import sys

subprocess.run([sys.executable, "examples/online_learning.py", "--out", "out", "--quick"], check=True, env=dict(os.environ, MPLBACKEND="Agg"))

# %%
# The script, ``examples/online_learning.py``:
#
# .. literalinclude:: ../../../examples/online_learning.py
#    :language: python
