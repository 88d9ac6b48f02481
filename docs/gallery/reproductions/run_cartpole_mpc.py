"""
Cart-pole under a cart limit
============================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 10 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

Stabilisation of the cart-pole near its cart limit ``|p| <= 0.5`` with an H = 10 MPC on PIKE (wrong mass and friction in the prior), the prior alone and the oracle, the limit as an exact-penalty constraint (the default) and as a hard one.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/cartpole_mpc.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/cartpole_mpc.py --out out          # the full study

**Writes** into ``--out``:

* ``cartpole_mpc.json``: stabilisation error, closed-loop cost, violations, failed steps and step times per run
* ``cartpole_mpc.png``: the closed loops

**Measured** (full run, seed 0, from the README's "Measured results"): all three stabilise with no solver failure; closed-loop cost PIKE 48.0 against 109 for the prior and 47.7 for the oracle, largest violation 0.4 mm against 3.8 cm; with ``hard=True`` the prior is infeasible on 260 of 500 steps.
"""

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("cartpole_mpc", "--quick")

# %%
# The script, ``examples/cartpole_mpc.py``:
#
# .. literalinclude:: ../../../examples/cartpole_mpc.py
#    :language: python
