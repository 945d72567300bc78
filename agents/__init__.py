"""Analytic controllers (PI, QLF-DOB, BLF-DSC) in the SB3 ``PolicyPredictor`` shape; docs/controllers.md."""

from typing import Any

from agents.base import Controller, build_controller, controller_names, make_controller

__all__ = ["Controller", "build_controller", "controller_names", "make_controller"]


def __getattr__(name: str) -> Any:
    if name == "CONTROLLERS":  # the registered names, read from the entry points when asked
        from agents import base

        return base.CONTROLLERS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
