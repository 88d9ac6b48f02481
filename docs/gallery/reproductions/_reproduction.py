"""Run one script of ``examples/`` for a gallery page and show the figures it writes.

Used by the ``run_*.py`` pages of this folder when the documentation is built (sphinx-gallery
runs them from this folder, which it puts on ``sys.path``; this module itself is not a page, see
``ignore_pattern`` in ``docs/conf.py``). The script runs in a subprocess, as a user would run it,
writing into a temporary folder; its PNG figures are then drawn as matplotlib figures at their own
pixel size, so that sphinx-gallery's matplotlib scraper puts them on the page.

Nothing is downloaded: the F-16 model's compiled step and data set caches are redirected into the
temporary folder too (``PIKEMPC_F16_CACHE``, ``PIKEMPC_F16_DATA``), so every build computes them
afresh and nothing is written to, or read from, ``~/.cache``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt

ROOT = Path(__file__).resolve().parents[3]  # docs/gallery/reproductions/ -> the repository root
TAIL = 25  # lines of the script's log shown on the page


def run(script: str, *options: str, timeout: float = 600.0) -> list[Path]:
    """Run ``examples/<script>.py --out DIR *options``, print what it reported and show its figures.

    Parameters
    ----------
    script : str
        The file name in ``examples/`` without ``.py``, e.g. ``"spring_mass_damper"``.
    *options : str
        Its command-line options besides ``--out`` (e.g. ``"--quick"``).
    timeout : float, default 600
        Seconds before the run counts as failed.

    Returns
    -------
    list of Path
        The PNG files it wrote (already shown), in name order.

    Raises
    ------
    RuntimeError
        If the script fails, or writes no figure.
    """
    command = ["examples/" + script + ".py", "--out", "out", *options]
    with tempfile.TemporaryDirectory(prefix=f"pikempc_docs_{script}_") as folder:
        out = Path(folder) / "out"
        env = dict(os.environ, MPLBACKEND="Agg", PIKEMPC_F16_CACHE=str(Path(folder) / "f16_compiled"),
                   PIKEMPC_F16_DATA=str(Path(folder) / "f16_data"))
        start = time.perf_counter()
        done = subprocess.run([sys.executable, *command[:2], str(out), *command[3:]], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=timeout)
        elapsed = time.perf_counter() - start
        log = _lines(done.stdout + done.stderr, folder)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed (exit {done.returncode}):\n" + "\n".join(log[-60:]))
        figures = sorted(out.glob("*.png"))
        if not figures:
            raise RuntimeError(f"{' '.join(command)} wrote no figure into --out")
        print(f"$ python {' '.join(command)}    # {elapsed:.0f} s at build time")
        print(*([f"[... {len(log) - TAIL} lines]"] if len(log) > TAIL else []), *log[-TAIL:], sep="\n")
        print("wrote:", ", ".join(p.name for p in sorted(out.iterdir())))
        for path in figures:
            _show(path)
    return [Path("out") / p.name for p in figures]


def _lines(text: str, folder: str) -> list[str]:
    """The log's lines as a terminal would show them (progress bars redrawn with ``\\r``: last state)."""
    lines = [line.rsplit("\r", 1)[-1].rstrip() for line in text.replace(folder + os.sep, "").splitlines()]
    return [line for line in lines if line]


def _show(path: Path) -> None:
    """Draw the PNG at ``path`` as a figure of its own pixel size (the scraper saves it as it was)."""
    image = plt.imread(path)
    height, width = image.shape[:2]
    dpi = 100
    figure = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    axes = figure.add_axes((0.0, 0.0, 1.0, 1.0))
    axes.imshow(image, interpolation="nearest")
    axes.set_axis_off()
