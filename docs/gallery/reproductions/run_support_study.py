"""
Falling back to the prior away from the data
============================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 10 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

A damped pendulum with a wrong g or no damping, data in a disc of radius R = 0.25 or 1 (M = 400, 5 seeds, with and without ``standardize``): is PIKE's error far from the data (3 and 6 data radii) bounded by the prior's? It compares the library defaults (``fallback="auto"``) with no fallback and with one shared length scale over a user grid.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/support_study.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/support_study.py --out out          # the full study

``--quick``: 2 seeds, M = 200 (about 15 s); the default run takes about 1.5 minutes on 2 cores.

**Writes** into ``--out``:

* ``support_study.json``: error ratios to the prior per case, radius and seed
* ``support_study.png``: error ratio against distance from the data

**Measured** (full run, seed 0, from the README's "Measured results"): With the defaults PIKE's error at 3 and 6 data radii is at most 1.0× the prior's on every case and seed; without the fallback the same selection reaches 1.34×, and one wide shared length scale 13×. Inside the data the fallback changes PIKE's error by under 5 %.
"""

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("support_study", "--quick")

# %%
# The script, ``examples/support_study.py``:
#
# .. literalinclude:: ../../../examples/support_study.py
#    :language: python
