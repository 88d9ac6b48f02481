"""
Tracking in a current the prior does not know
=============================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 15 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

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

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("unicycle_current", "--quick")

# %%
# The script, ``examples/unicycle_current.py``:
#
# .. literalinclude:: ../../../examples/unicycle_current.py
#    :language: python
