"""Amplitude- and rate-limited actuators for δ_Tψ (thrust-vector yaw angle) and δ_a (aileron).

The paper's limits (section IV.B.1): |δ| ≤ 20°, |δ̇| ≤ 50°/s for both inputs. Every
controller (LQR, pole placement, RL agents, region maps) commands through :meth:`Actuators.step`,
so they all face the same saturation.

The actuator is a rate limiter sampled at the control period dt: over one period the applied
deflection moves in a straight line from δ_k toward the (amplitude-limited) command, by at
most rate·dt. The plant sees that ramp (first-order hold, :meth:`LateralDynamics.discretize`),
so |δ| ≤ δ_max and |δ̇| ≤ rate hold at every instant, not only at the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

INPUT_NAMES = ("delta_t", "delta_a")


@dataclass(frozen=True)
class Actuators:
    """Limits of the two inputs, in rad and rad/s, ordered as :data:`INPUT_NAMES`."""

    max_rad: np.ndarray
    rate_rad_s: np.ndarray

    @classmethod
    def from_degrees(cls, max_deg=(20.0, 20.0), rate_dps=(50.0, 50.0)) -> "Actuators":
        m = np.radians(np.broadcast_to(np.asarray(max_deg, float), (2,))).copy()
        r = np.radians(np.broadcast_to(np.asarray(rate_dps, float), (2,))).copy()
        if np.any(~(m > 0)) or np.any(~(r > 0)):
            raise ValueError(f"actuator limits must be > 0, got max {max_deg} deg, rate {rate_dps} deg/s")
        return cls(m, r)

    @classmethod
    def from_aircraft(cls, aircraft, rate_limits: bool = True) -> "Actuators":
        """The aircraft's limits; ``rate_limits=False`` makes the rate unbounded (amplitude only)."""
        rate = aircraft.deflection_rate_max_dps if rate_limits else math.inf
        return cls.from_degrees(aircraft.deflection_max_deg, rate)

    def step(self, delta: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
        """Applied deflection after one control period.

        Parameters
        ----------
        delta : (N, 2) array
            Applied deflections at the start of the period, rad (inside the limits).
        command : (N, 2) array
            Commanded deflections, rad; beyond ±δ_max they saturate (that is the actuator).
        dt : float
            Control period, s.

        Returns
        -------
        (N, 2) array
            Applied deflections at the end of the period, rad.
        """
        target = np.clip(command, -self.max_rad, self.max_rad)
        step = self.rate_rad_s * dt
        new = delta + np.clip(target - delta, -step, step)
        # the sum can round one ulp past the limit; keep the bound exact
        return np.clip(new, -self.max_rad, self.max_rad, out=new)
