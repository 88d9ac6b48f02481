"""
A chance constraint past an obstacle
====================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 10 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

The unicycle drives to a goal past a disk of radius 0.3 under the embedded chance constraint ``P(y in disk | x, u) <= delta``: the action-set LP (exact indicator, mixed policy sampled, or sampled among feasible actions) against an H = 10 NLP MPC (smoothed indicator). The embedded collision probability at each visited state is calibrated against 2000 Monte Carlo draws of the true plant.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/unicycle_obstacle.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/unicycle_obstacle.py --out out          # the full study

``--quick``: 30 steps and one seed (else 40 steps, 3 seeds), both forms; ``--horizon`` and ``--M`` set the MPC horizon and the samples.

**Writes** into ``--out``:

* ``unicycle_obstacle.json``: clearances, calibration errors, costs per controller, form and seed
* ``unicycle_obstacle.png``: the paths past the obstacle

**Measured** (full run, seed 0, from the README's "Measured results"): Calibration (mean / max absolute error of the embedded probability): one-step LP 0.008 / 0.32 in the residual form against 0.042 / 0.97 in the paper form; H = 10 MPC 0.000 / 0.000 and 0.007 / 0.17. With ``mixed="feasible"`` the residual-form LP enters the disk on none of 3 seeds; the H = 10 MPC keeps a clearance of 0.29–0.30 in either form.
"""

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("unicycle_obstacle", "--quick")

# %%
# The script, ``examples/unicycle_obstacle.py``:
#
# .. literalinclude:: ../../../examples/unicycle_obstacle.py
#    :language: python
