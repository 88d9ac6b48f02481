"""
F-16 trajectory prediction (PAPER.md 5.2)
=========================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 5 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

The embedding maps an initial condition (13 states) to the whole closed-loop trajectory of AeroBench's F-16 under LQR and GCAS (:mod:`pikempc.models.f16`). PIKE, the data-driven embedding and the prior are compared for four prior readings on the same samples, and the data efficiency is swept over M.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/f16_prediction.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/f16_prediction.py --out out          # the full study

``--quick``: M = 100, 20 test cases, 3 s trajectories, the sweep over M in 25, 50, 100.

The closed-loop runs (the true plant and the four prior readings, from the samples and the test set) are tasks of :mod:`pikempc.experiments`, 100 initial conditions each, on ``--executor serial|processes|dask`` (default processes, serial with ``--quick``), ``--workers N`` and ``--scheduler ADDRESS``; ``--cache DIR`` keeps their records, so a rerun simulates only what is missing; ``--seeds K`` repeats the study on the data seeds ``--seed`` to ``--seed`` + K - 1 (``by_seed`` and ``across_seeds`` in the JSON). Every executor writes the same JSON, timings aside::

    MPLBACKEND=Agg .venv/bin/python examples/f16_prediction.py --out out --seeds 3 --executor processes --workers 2 --cache out/f16_cache

**Writes** into ``--out``:

* ``f16_prediction.json``: per-state RMSE per method and reading, prior divergence counts, timings, the sweep over M, the per-seed summaries
* ``f16_prediction_<reading>.png``: states against time (true, prior, PIKE, data-driven) for a few test cases
* ``f16_prediction_by_M.png``: RMSE against M

**Measured** (full run, seed 0, from the README's "Measured results"): M = 500, 50 held-out initial conditions, prior ``tables``: RMSE of h 22.4 ft (PIKE), 29.5 ft (data-driven), 35.0 ft (prior); ψ 0.0044, 0.0060, 0.0081 rad. PIKE's margin over the data-driven embedding is largest with little data (1.9× in h at M = 50) and shrinks as M grows (1.3× at M = 500).
"""

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("f16_prediction", "--quick")

# %%
# The script, ``examples/f16_prediction.py``:
#
# .. literalinclude:: ../../../examples/f16_prediction.py
#    :language: python
