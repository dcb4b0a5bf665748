"""Departure criteria of the paper's section III, from the linear aerodynamics at α0.

* Directional departure parameter  C_nβ,dyn = C_nβ − (I_z/I_x) C_lβ sin α   (departure if < 0)
* Lateral control departure parameter  LCDP = C_nβ − C_lβ C_nδa / C_lδa     (reversal if < 0),
  the paper's C_nβ (1 − C_lβ C_nδa / (C_nβ C_lδa)) multiplied out so that C_nβ = 0 is finite
* Damping-in-roll parameter  C_lp + C_lβ sin α                              (wing rock if > 0)

For the lag models C_lβ, C_nβ are the static values (attached + vortex part, the k → 0 limit)
and C_lp the attached one; for the derivative model the forced-oscillation values at its k.
All derivatives per rad; sign convention: C_lβ < 0 and C_nβ > 0 are stable.
"""

from __future__ import annotations

import math

from ..aero import make_aero


def criteria(alpha_deg: float, model: str = "unsteady", k: float | None = None, aircraft=None,
             aero=None) -> dict:
    """The three departure parameters at α0 (deg); see the module docstring."""
    aero = aero if aero is not None else make_aero(aircraft, model, k)
    ac = aero.aircraft
    lin = aero.linear(alpha_deg)
    s = math.sin(math.radians(alpha_deg))
    clb, cnb = lin.static_beta("Cl"), lin.static_beta("Cn")
    d = lin.derivs
    return {
        "alpha": float(alpha_deg),
        "Cn_beta_dyn": cnb - ac.Iz_kgm2 / ac.Ix_kgm2 * clb * s,
        "LCDP": cnb - clb * d["Cn"]["da"] / d["Cl"]["da"],
        "roll_damping": d["Cl"]["p"] + clb * s,
    }
