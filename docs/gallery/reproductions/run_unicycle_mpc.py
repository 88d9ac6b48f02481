"""
H-step MPC on the tracking problem
==================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 10 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

PIKE (M = 500, σ = 0.75, λ by leave-one-out) as the prediction model of an MPC with continuous inputs for horizons H in {1, 5, 10}, next to the one-step action-set controller on the same embedding, in the residual and the paper form.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/unicycle_mpc.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/unicycle_mpc.py --out out          # the full study

``--quick``: 2 seeds instead of 5; ``--M`` sets the number of samples.

**Writes** into ``--out``:

* ``unicycle_mpc.json``: E per method, horizon and seed
* ``unicycle_mpc.png``: the trajectories

**Measured** (full run, seed 0, from the README's "Measured results"): E over 5 seeds, median [min, max], residual form: one-step action set 2.64 [2.06, 3.67]; H = 5 0.283 [0.275, 0.307]; H = 10 0.283 [0.273, 0.313]. The H = 10 MPC on the prior alone gets 0.288, on the oracle 0.272.
"""

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("unicycle_mpc", "--quick")

# %%
# The script, ``examples/unicycle_mpc.py``:
#
# .. literalinclude:: ../../../examples/unicycle_mpc.py
#    :language: python
