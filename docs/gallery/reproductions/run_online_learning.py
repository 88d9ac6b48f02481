"""
Online learning in a current
============================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 5 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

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

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("online_learning", "--quick")

# %%
# The script, ``examples/online_learning.py``:
#
# .. literalinclude:: ../../../examples/online_learning.py
#    :language: python
