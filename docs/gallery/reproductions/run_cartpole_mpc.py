"""
Cart-pole under a cart limit
============================

.. note::

   This reproduction is **not run when the documentation is built** (it takes from under a
   minute in its ``--quick`` mode to many minutes); run it yourself as shown below.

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

# The same from Python: run the script of examples/ (from the repository root).
import os
import subprocess
import sys

subprocess.run([sys.executable, "examples/cartpole_mpc.py", "--out", "out", "--quick"], check=True, env=dict(os.environ, MPLBACKEND="Agg"))

# %%
# The script, ``examples/cartpole_mpc.py``:
#
# .. literalinclude:: ../../../examples/cartpole_mpc.py
#    :language: python
