"""BLAS threads of the example scripts: set from ``--blas-threads`` before numpy is imported.

Single-threaded BLAS unless asked otherwise: the per-step work of the controllers is small,
and on shared 2-core machines OpenBLAS threads competing with other processes slow the O(M^3)
factorisations down by large factors (a 500 x 500 Cholesky about 100x). ``--blas-threads K``,
or the variables already set in the environment, override this.

Usage, at the top of a script (before ``import numpy``)::

    import _blas
    parser = argparse.ArgumentParser()
    _blas.add_argument(parser)
    args = parser.parse_args()
    _blas.configure(args.blas_threads)
"""

from __future__ import annotations

import argparse
import os

__all__ = ["BLAS_VARIABLES", "add_argument", "seeded_parser", "configure"]

BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def add_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--blas-threads K`` to ``parser``."""
    parser.add_argument("--blas-threads", type=int, default=None, help="BLAS threads (default 1 unless set in the environment)")


def seeded_parser(description: str, quick_help: str) -> argparse.ArgumentParser:
    """The options of a multi-seed example: ``--out``, ``--quick``, ``--seed``, ``--seeds`` and ``--blas-threads``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", required=True, help="output directory for the JSON and the figure")
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--seed", type=int, default=0, help="base seed (data and disturbance streams derive from it)")
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds (default 5, or 2 with --quick)")
    add_argument(parser)
    return parser


def configure(threads: int | None) -> None:
    """Set the BLAS thread variables: to ``threads`` when given, else to 1 unless already set.

    Has an effect only before numpy (and its BLAS) is first imported.
    """
    if threads is not None and threads < 1:
        raise SystemExit(f"--blas-threads: expected a positive integer, got {threads}")
    for var in BLAS_VARIABLES:
        if threads:
            os.environ[var] = str(threads)
        else:
            os.environ.setdefault(var, "1")
