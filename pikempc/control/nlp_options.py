"""Quiet CasADi ``nlpsol`` options shared by the continuous-input controllers."""

from __future__ import annotations

from typing import Any

from ..base.errors import ValidationError

__all__ = ["quiet_nlp_options"]

_QUIET = {
    "ipopt": {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False},
    "sqpmethod": {
        "qpsol": "qrqp",
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    },
}


def quiet_nlp_options(solver: str, extra: dict[str, Any] | None = None, jit: bool = False) -> dict[str, Any]:
    """Options for ``casadi.nlpsol(..., solver, ...)``: silent, no exception on failure, then ``extra``.

    Parameters
    ----------
    solver : {"ipopt", "sqpmethod"}
    extra : dict, optional
        Tuning and user options, applied last.
    jit : bool
        Compile the NLP's functions with CasADi's JIT (needs a C compiler).
    """
    if solver not in _QUIET:
        raise ValidationError(f"solver: expected one of {sorted(_QUIET)}, got {solver!r}")
    opts: dict[str, Any] = {**_QUIET[solver], "error_on_fail": False}
    if jit:
        opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}})
    opts.update(extra or {})
    return opts
