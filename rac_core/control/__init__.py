"""Closed-loop visual MPC."""

from rac_core.control.controller import Controller, PlanStep

__all__ = ["Controller", "PlanStep"]
