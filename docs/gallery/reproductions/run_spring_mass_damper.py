"""
Spring-mass-damper prediction (PAPER.md 5.1)
============================================

.. note::

   The figures on this page are from the ``--quick`` mode, run when the documentation is built
   (about 5 s on 2 cores); the command and the end of its log are shown below the code. The
   numbers under **Measured** are from the full study, whose figures differ.

PIKE, the data-driven embedding and the prior alone predict a damped oscillator whose prior has no damping, for M from 5 to 5000 samples, with the paper's hyperparameters (σ = 0.2, λ = 1/M²) and with leave-one-out tuning. ``make demo`` runs its quick mode.

**Run** from the repository root (headless; every reproduction accepts ``--out DIR``,
``--seed N`` and ``--quick``)::

    MPLBACKEND=Agg .venv/bin/python examples/spring_mass_damper.py --out out --quick
    MPLBACKEND=Agg .venv/bin/python examples/spring_mass_damper.py --out out          # the full study

``--quick``: a shorter list of M and fewer seeds (well under a minute); the full study (all M up to 5000, five data seeds) takes about 11 minutes, most of it the leave-one-out selection at M = 5000.

**Writes** into ``--out``:

* ``spring_mass_damper_phase.png``: 2 × 4 phase plots with the paper's hyperparameters
* ``spring_mass_damper_error.png``: cumulative 100-step error against M, both settings
* ``spring_mass_damper.json``: the error study per M, both settings, and the partial-region generalisation check

**Measured** (full run, seed 0, from the README's "Measured results"): Median cumulative 100-step error over 100 initial states and 5 data seeds (the prior alone: 5.53): in the paper setting PIKE is 17–48× better than the data-driven embedding for M ≤ 200 (e.g. 0.015 against 0.41 at M = 100), which needs M ≈ 2500 to catch up; fitted on the partial region and tested on the full one PIKE's median error is 0.094 against 1.25. With leave-one-out tuning the two are within 0.8–2.3× of each other from M ≈ 20 on.
"""

# Run at build time: the quick mode as a user runs it (a subprocess from the repository root,
# writing into a temporary folder); ``_reproduction.py``, next to this page in docs/gallery/
# reproductions, prints the end of its log and draws the PNG figures it wrote.
import _reproduction

_reproduction.run("spring_mass_damper", "--quick")

# %%
# The script, ``examples/spring_mass_damper.py``:
#
# .. literalinclude:: ../../../examples/spring_mass_damper.py
#    :language: python
