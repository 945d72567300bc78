"""Analytic controllers (PI, QLF-DOB, BLF-DSC) in the SB3 ``PolicyPredictor`` shape; docs/controllers.md."""

from agents.base import CONTROLLERS, Controller, build_controller, controller_names, make_controller

__all__ = ["CONTROLLERS", "Controller", "build_controller", "controller_names", "make_controller"]
