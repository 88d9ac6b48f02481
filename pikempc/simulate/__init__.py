"""Closed-loop simulation of any plant under any controller."""

from .closed_loop import SimulationResult, simulate

__all__ = ["SimulationResult", "simulate"]
