"""
Nonholonomic target tracking (PAPER.md 5.3)
===========================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 10 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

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

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("unicycle_tracking", "--quick")

# %%
# The script, ``examples/unicycle_tracking.py``:
#
# .. literalinclude:: ../../../examples/unicycle_tracking.py
#    :language: python
