"""PI baseline of section IV: ``u = k_p (y_d - x_1) + k_i * integral (y_d - x_1) dt`` (SI, V/m).

The integral is advanced by forward Euler at the control period. Anti-windup is conditional
integration: while the unsaturated command is beyond ``+-u_max`` and the error would drive it
further out, the integrator is frozen (the paper does not say how its PI handles saturation).
"""

from __future__ import annotations

from agents.base import Y_D, Y
from agents.pi import PIConfig
from reference_laws.base import ActuatorController, Meas

__all__ = ["PIConfig", "PIController"]


class PIController(ActuatorController):
    """PI position controller of one actuator (see the module docstring)."""

    signals = ("z1", "integral", "u")

    def reset(self) -> None:
        """Zero the integrator and clear the log."""
        super().reset()
        self.integral = 0.0

    def compute(self, m: Meas) -> float:
        """Valve voltage [V] for the measurements ``m``."""
        c = self.config
        e = m[Y_D] - m[Y]  # tracking error y_d - y [m]
        u_max = self.params.u_max
        u = c.k_p * e + c.k_i * (self.integral + e * self.dt)
        saturated = (u > u_max and e > 0.0) or (u < -u_max and e < 0.0)
        if not (c.anti_windup and saturated):
            self.integral += e * self.dt
        u = c.k_p * e + c.k_i * self.integral
        u = min(max(u, -u_max), u_max)
        self._record((-e, self.integral, u))
        return u
