"""Closed-loop simulation of any plant under any controller."""

from .closed_loop import SimulationResult, simulate, tracking_errors

__all__ = ["SimulationResult", "simulate", "tracking_errors"]
