"""Aerodynamic models: one database, three views.

Why one module of this length: the three views are kept side by side because each is defined
through another — the derivative view is computed from the unsteady parameters, and the
nonlinear lag is built so that its linearisation at β = 0 *is* the unsteady model — so a
change to one is read against the others in one place. Most of the lines are the nonlinear
lag (:class:`NonlinearLag`, :class:`NonlinearLagSet`, :func:`hysteresis_schedule`); that is
the part to move into a module of its own (a pure move) if it grows further.

All three views read the same tables of an :class:`~highalpha_env.aircraft.Aircraft`:

``unsteady`` (eq. 10–11)
    C = C_β,att β + C_p,att p̂ + C_r,att r̂ + C_δa δa + C_d, with one first-order lag state per
    moment coefficient, τ dC_d/dt̂ + C_d = C_β,d β (t̂ = 2tV/b).
``derivative`` (eq. 9) at reduced frequency k
    The conventional derivatives a forced-oscillation test at k would measure, *computed* from
    the unsteady parameters (never tabulated) so that the two views cannot drift apart. For
    β = β₀ sin(k t̂) the lag's steady response is
    C_d = C_β,d f β − τ C_β,d f dβ/dt̂ with f = 1/(1 + τ²k²).
    In roll oscillation β = φ sin α0 and p̂ = dφ/dt̂, so dβ/dt̂ = p̂ sin α0; in yaw oscillation
    β = −ψ cos α0 and r̂ = dψ/dt̂, so dβ/dt̂ = −r̂ cos α0. Hence (eq. 4 generalised)::

        C_β,fo(k) = C_β,att + C_β,d f
        C_p,fo(k) = C_p,att − τ C_β,d sin α0 f
        C_r,fo(k) = C_r,att + τ C_β,d cos α0 f

    ``tests/test_aero.py`` checks these against the Fourier coefficients of a simulated
    forced oscillation.
``nonlinear`` (eq. 6, 15, Fig. 3, 7)
    The lag states follow eq. (6): dC_d/dt̂ = k0 + k1 ΔC + k2 ΔC² + k3 ΔC³ with
    ΔC = C_st(α0, β) − C_att(α0, β) − C_d (:class:`NonlinearLag`):

    * the vortex part of the static curve C_st − C_att = C_β,d s tanh(φ/s), φ = β + c₃β³: odd,
      steepening with |β| (the windward vortex bursts first; tables ``C*_d_cubic``) and
      saturating at C_β,d s for |β| ≫ s (tables ``C*_d_sat_deg``) instead of growing without bound;
    * k1 = 1/τ(|β|) and the attached derivative C_lβ,att(|β|), both corrected with sideslip in
      the form of Fig. 7: constant up to ψ₁, joined by :func:`smoothstep` to their large-sideslip
      values (τ₂ = ratio·τ₁, C_lβ,att·att_ratio) at ψ₂; the attached rolling moment is
      C_l,att(β) = ∫₀^β C_lβ,att(|b|) db;
    * k0, k2, k3 as α tables (``Cl_k0``, ``Cl_k2``, ``Cl_k3``) weighted by a band of |β| (``[nonlinear]
      hyst_beta1_deg … hyst_beta2_deg``, ramps of ``hyst_ramp_deg``), zero near β = 0:
      k0(β) = k0,tab sign(β) w(|β|) c(|β|), k2 = k2,tab sign(β) w, k3 = k3,tab w, times τ₁/τ(|β|)
      (the Fig. 7 slowing acts on the whole right-hand side). k0 odd and k2 odd keep the model
      antisymmetric in β like the wing; c(|β|) = 1 − 2 smoothstep runs from +1 at the band's
      start to −1 at its end. The delta65 tables use only k3 > 0 (k0 = k2 = 0, no fold): the
      time scale shortens with amplitude (paper §II.B.2);
    * the static hysteresis of Fig. 3 (α0 = 30–35°) by construction (:func:`hysteresis_schedule`):
      eq. (6)'s k0, k2, k3 derived from what is physical, the fold height A (``Cl_hyst_height``),
      the |β| of the two jumps (``[nonlinear] hyst_fold_down_deg``, ``hyst_fold_up_deg``), τ and a
      strength σ_max (``Cl_hyst_strength``; a fold exists iff σ_max > 2/3, i.e. k2² > 3 k1 k3):
      exactly one loop per sign of β, none elsewhere, never below the static curve.

    With every band and fold term zero near β = 0 and τ, C_lβ,att flat up to ψ₁, its linearisation at
    β = 0 is exactly the unsteady model (``tests/test_aero.py`` checks a numerical Jacobian).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .aircraft import Aircraft

COEFFICIENTS = ("Cy", "Cl", "Cn")
VARIABLES = ("beta", "p", "r", "da")  # per rad; p, r as p̂ = pb/2V, r̂ = rb/2V
MODELS = ("unsteady", "derivative", "nonlinear")
DEFAULT_K = 0.046  # paper Fig. 9: the middle of its three reduced frequencies


@dataclass(frozen=True)
class Lag:
    """One aerodynamic lag state τ dC_d/dt̂ + C_d = C_β,d β on coefficient ``coefficient``."""

    coefficient: str  # "Cl" or "Cn"
    beta_d: float  # per rad
    tau: float  # in t̂ = 2tV/b

    @property
    def state_name(self) -> str:
        return f"{self.coefficient}_d"


@dataclass(frozen=True)
class LinearAero:
    """Linear aerodynamics at one α0.

    ``derivs[c][v]`` is ∂c/∂v per rad for c in :data:`COEFFICIENTS`, v in :data:`VARIABLES`
    (rates non-dimensional: p̂ = pb/2V, r̂ = rb/2V). ``lags`` lists the lag states.
    """

    alpha_deg: float
    derivs: dict
    lags: tuple

    def static_beta(self, coefficient: str) -> float:
        """Static sideslip derivative C_β,att + C_β,d (the k → 0 limit), per rad."""
        return self.derivs[coefficient]["beta"] + sum(
            g.beta_d for g in self.lags if g.coefficient == coefficient)


def smoothstep(x, x0, x1):
    """Quintic smoothstep: 0 for x ≤ x0, 1 for x ≥ x1, s³(10 − 15s + 6s²) between (s = (x−x0)/(x1−x0)).

    Continuous first and second derivatives, so a right-hand side built from it keeps RK4's
    fourth order. Elementwise, any broadcastable shapes; ``x1 > x0`` (same units as ``x``).
    """
    s = np.maximum((x - x0) / (x1 - x0), 0.0)
    s = np.minimum(s, 1.0)  # s in [0, 1]; np.clip's wrapper alone costs more than both
    return s * s * s * (10.0 + s * (6.0 * s - 15.0))


def smoothstep_integral(x, x0, x1):
    """∫_{−∞}^x :func:`smoothstep` (t, x0, x1) dt: 0 below x0, (x1 − x0)(5s⁴/2 − 3s⁵ + s⁶) between,
    (x1 − x0)/2 + (x − x1) beyond x1 (same units as ``x``)."""
    d = x1 - x0
    s = np.minimum(np.maximum((x - x0) / d, 0.0), 1.0)
    return d * s * s * s * s * (2.5 + s * (s - 3.0)) + np.maximum(x - x1, 0.0)


@dataclass(frozen=True)
class NonlinearLag:
    """Eq. (6) for one lag state (module docstring): static vortex part, τ(|β|) and C_β,att(|β|)
    of Fig. 7, and k0, k2, k3.

    ``k0``, ``k2``, ``k3`` are constant terms (a fitted model's, sysid); ``k0_band``,
    ``k2_band``, ``k3_band`` the band-weighted ones of the aircraft tables; ``hyst_*`` the
    constructed fold (:func:`hysteresis_schedule`). Defaults reproduce
    the earlier model: no saturation (``sat = inf``), no attached correction, no band.
    """

    coefficient: str
    beta_d: float  # per rad
    cubic: float  # c₃, 1/rad²
    tau1: float  # t̂, small-amplitude value (the unsteady model's τ)
    tau_ratio: float  # τ₂/τ₁ at large sideslip
    psi1: float  # rad, τ and C_β,att start to change
    psi2: float  # rad, they reach their large-sideslip values
    k0: float
    k2: float
    k3: float
    sat: float = math.inf  # rad, saturation sideslip s of the static vortex part
    att_beta: float = 0.0  # C_β,att per rad (small-sideslip attached derivative)
    att_ratio: float = 1.0  # C_β,att(|β| ≥ ψ₂) / C_β,att
    band1: float = 0.0  # rad, hysteresis band start (full weight from here)
    band2: float = 0.0  # rad, band end (full weight up to here)
    ramp: float = 1.0  # rad, width of the ramps into and out of the band
    k0_band: float = 0.0  # 1/t̂
    k2_band: float = 0.0  # 1/t̂ per unit C
    k3_band: float = 0.0  # 1/t̂ per unit C²
    hyst_strength: float = 0.0  # σ_max of the constructed fold (:func:`hysteresis_schedule`); folds iff > 2/3
    hyst_height: float = 0.0  # A, the fold height in C (the loop's branches are A apart)
    hyst_down: float = 0.0  # rad, |β| where a decreasing sweep jumps back to the backbone
    hyst_up: float = 0.0  # rad, |β| where an increasing sweep jumps off the backbone
    hyst_ramp: float = 1.0  # rad, width of the strength ramp (phase 1 of hysteresis_schedule)

    def __post_init__(self):
        # derived constants (not fields: ==, repr and replace() are unaffected), so that the
        # right-hand side, evaluated 4 times per RK4 step on every row, does not recompute them
        for name, value in (("_dtau", self.tau_ratio - 1.0), ("_datt", self.att_ratio - 1.0),
                            ("_fig7_tau", self.tau_ratio != 1.0), ("_fig7_att", self.att_ratio != 1.0),
                            ("_has_k0", self.k0 != 0.0), ("_has_k2", self.k2 != 0.0),
                            ("_has_k3", self.k3 != 0.0), ("_has_sat", math.isfinite(self.sat)),
                            ("_bd_sat", self.beta_d * self.sat), ("_inv_d", 1.0 / (self.psi2 - self.psi1) if self.psi2 != self.psi1 else math.inf),
                            ("_att_gain", self.att_beta * (self.att_ratio - 1.0)),
                            ("_has_band", self.k0_band != 0.0 or self.k2_band != 0.0 or self.k3_band != 0.0),
                            ("_shape", (self.psi1, self.psi2, self.tau_ratio, self.band1, self.band2, self.ramp)),
                            ("_has_hyst", self.hyst_strength > 0.0 and self.hyst_height > 0.0)):
            object.__setattr__(self, name, value)
        if self._has_hyst:
            A = self.hyst_height
            edges = hysteresis_schedule(self.hyst_down, self.hyst_up, self.hyst_ramp)
            # eq. (6)'s k0, k2, k3 of the constructed fold per unit weight (hysteresis_schedule), in 1/t̂:
            # k0 = K A/τ₁, k2 = 3/(τ₁ A), k3 = 2/(τ₁ A²); the weights carry σ_max and τ₁/τ(|β|)
            object.__setattr__(self, "_hyst", (edges, HYST_REACH * A / self.tau1, 3.0 / (self.tau1 * A),
                                               2.0 / (self.tau1 * A * A)))

    def static_delta(self, beta, beta2=None):
        """C_st − C_att: vortex contribution to the static curve, for β in rad (``beta2``: β², if at hand)."""
        bb = beta * beta if beta2 is None else beta2
        phi = self.cubic * bb
        if not isinstance(phi, np.ndarray):  # a scalar: no in-place operations
            phi = (1.0 + phi) * beta
            return self._bd_sat * np.tanh(phi / self.sat) if self._has_sat else self.beta_d * phi
        phi += 1.0
        phi *= beta
        if self._has_sat:
            phi /= self.sat
            return self._bd_sat * np.tanh(phi, out=phi)
        return self.beta_d * phi

    def tau(self, beta):
        """τ(|β|) of Fig. 7, in t̂: τ₁ up to ψ₁, τ₂ = ratio·τ₁ beyond ψ₂, :func:`smoothstep` between.

        Fig. 7 draws a straight line between ψ₁ and ψ₂; the smoothstep joins them with
        continuous first and second derivatives, so the right-hand side stays smooth for RK4.
        """
        return self.tau1 * (1.0 + self._dtau * smoothstep(np.abs(beta), self.psi1, self.psi2))

    def attached(self, beta):
        """C_att(β) = ∫₀^β C_β,att(|b|) db, the attached-flow sideslip moment with Fig. 7's correction.

        Fig. 7 corrects the derivative C_β,att with sideslip, so the moment is its integral: slope
        C_β,att up to ψ₁ and att_ratio·C_β,att beyond ψ₂, joined by :func:`smoothstep`, whose
        integral is closed form (:func:`smoothstep_integral`).
        """
        a = np.abs(beta)
        return self.att_beta * (beta + self._datt * np.sign(beta) * smoothstep_integral(a, self.psi1, self.psi2))

    def band_weight(self, beta):
        """w(|β|): 1 on [band1, band2], 0 below band1 − ramp and above band2 + ramp, smoothstep ramps."""
        a = np.abs(beta)
        return smoothstep(a, self.band1 - self.ramp, self.band1) * (1.0 - smoothstep(a, self.band2, self.band2 + self.ramp))

    def rate_hat(self, beta, Cd):
        """dC_d/dt̂ of eq. (6).

        ΔC/τ(|β|) + k0 + k2 ΔC² + k3 ΔC³ + (τ₁/τ(|β|)) w(|β|) (sign β k0_b c(|β|) + sign β k2_b ΔC²
        + k3_b ΔC³) with c(|β|) = 1 − 2 smoothstep(|β|, band1, band2); a term whose coefficient
        is 0 is left out, and so are the Fig. 7 and band terms when no |β| of the batch reaches
        ψ₁ or band1 − ramp (where they are exactly 1 and 0).
        """
        return self.evaluate(beta, Cd, attached=False)[0]

    def evaluate(self, beta, Cd, attached: bool = True):
        """(dC_d/dt̂ of :meth:`rate_hat`, C_att(β) of :meth:`attached` or None) sharing |β| and Fig. 7's s.

        The same formulas as the single-purpose methods; one pass for the dynamics' right-hand side
        (:class:`NonlinearLagSet` evaluates several lags with the same numbers).
        """
        beta = np.asarray(beta, dtype=float)
        if beta.ndim == 0:  # the in-place steps below need arrays
            r, att = self.evaluate(beta[None], np.asarray(Cd, dtype=float)[None], attached)
            return r[0], (None if att is None else att[0])
        t = _sideslip_terms(self, beta, np.abs(beta), self._fig7_tau, attached and self._fig7_att, self._has_band,
                             self.k0_band != 0.0 or self.k2_band != 0.0, self.k0_band != 0.0)
        dC = self.static_delta(beta) - Cd
        r = self._rate(dC, t)
        _add_hysteresis(self, r, dC, beta, np.abs(beta), t[0])
        att = None
        if attached:
            att = self.att_beta * beta
            if self._fig7_att and t[4] is not None:
                att = att + self._att_gain * t[4]
        return r, att

    def _rate(self, dC, t):
        """dC_d/dt̂ from ΔC and the shared sideslip terms ``t`` of :func:`_sideslip_terms`."""
        g, W, sgW, sgcW, _ = t
        if g is None:
            r = dC / self.tau1
        else:
            r = dC * g
            r /= self.tau1
        _add_polynomial(self, r, dC, W if self._has_band else None, sgW, sgcW)
        return r


def _add_polynomial(lag, r, dC, W, sgW, sgcW):
    """``r += k0 + k2 ΔC² + k3 ΔC³`` and, with ``W`` (the band weight w τ₁/τ; None: no band term),
    ``w τ₁/τ (sign β k0_b c + sign β k2_b ΔC² + k3_b ΔC³)``: the polynomial terms of eq. (6), in
    place on ``r`` (a row of :class:`NonlinearLagSet`'s (L, N) array or one lag's rates); the
    |β| factors ``sgW`` = sign β W and ``sgcW`` = c sign β W are shared between lags."""
    if lag._has_k0:
        r += lag.k0
    if lag._has_k2:
        r += lag.k2 * dC * dC
    if lag._has_k3:
        r += lag.k3 * dC * dC * dC
    if W is not None:
        if lag.k0_band != 0.0:
            r += lag.k0_band * sgcW
        u = lag.k3_band * W
        u *= dC
        if lag.k2_band != 0.0:
            u += lag.k2_band * sgW
        u *= dC
        u *= dC
        r += u


#: K, the reach of the constructed fold's offset (:func:`hysteresis_schedule`): the return path must
#: pass above the cusp (σ, κ) = (2/3, 1/6) of u − 3σu² + 2σu³ with a margin; with K = 0.3 it passes so
#: close that the returning branch drops by 0.6 A within 0.5° of |β| (a near-fold that a sweep at
#: 0.001° per t̂ already shows as a second loop); 0.6 keeps it gentle.
HYST_REACH = 0.6
_FOLD_MAX = math.sqrt(3.0) / 18.0  # local maximum of u − 3u² + 2u³, at u = (3 − √3)/6


def _inverse_smoothstep(y):
    """s in [0, 1] with :func:`smoothstep` (s, 0, 1) = y (0 < y < 1): the quintic is increasing there."""
    from scipy.optimize import brentq
    return brentq(lambda s: s ** 3 * (10.0 + s * (6.0 * s - 15.0)) - y, 0.0, 1.0, xtol=1e-14)


def hysteresis_schedule(down, up, ramp):
    """|β| edges (b0, b1, b2, b3, rad) of the constructed static hysteresis loop with its fold positions.

    The fold is built in the normalised lag distance u = −sign β ΔC / A (A the fold height):

        dC_d/dt̂ = −sign β (A/τ) [u − 3σ u² + 2σ u³ − κ],

    i.e. eq. (6) with k1 = 1/τ, k2 = 3σ sign β/(τA), k3 = 2σ/(τA²), k0 = κ A sign β/τ. Why these
    shapes: a cubic F(ΔC) = k0 + k1 ΔC + k2 ΔC² + k3 ΔC³ has turning points iff F′ = k1 + 2 k2 ΔC
    + 3 k3 ΔC² has two real roots, i.e. iff (2k2)² > 12 k1 k3, **k2² > 3 k1 k3**; only then can
    two equilibria meet and vanish (a fold) as β moves k0. (The paper's D = k2² − 4 k1 k3 > 0,
    three real roots at k0 = 0, is sufficient, not necessary.) Here k2² > 3 k1 k3 ⇔ 9σ² > 6σ ⇔
    σ > 2/3; the cusp, where the fold is born, sits at σ = 2/3, κ = 1/6, u = 1/2.

    The loop is made by a path in (σ, κ) that crosses the three-equilibrium region once and comes
    back round its cusp, with smoothstep (C²) schedules in |β| (σ_max the tabulated strength,
    S(x; a, b) = :func:`smoothstep`, F = 1 − S(|β|; bf, b3) the return):

        σ = σ_max S(|β|; b0, b1) F,   κ = K σ_max S(|β|; b1, b2) F

    1. [b0, b1]: σ rises at κ = 0. At κ = 0, u = 0 (the backbone, ΔC = 0) is an equilibrium for
       every σ; a second stable one (u ≈ 1, ΔC = −A sign β) exists for σ > 8/9.
    2. [b1, b2]: κ rises toward K σ_max at σ = σ_max. An increasing sweep leaves the backbone
       branch where it ends, at κ = √3/18 (the local maximum of u − 3u² + 2u³): **up**.
    3. [bf, b3] = [up + ramp/3, up + ramp/3 + 2 ramp], overlapping the end of 2: σ and κ fall
       together (both times F) to 0. With K = :data:`HYST_REACH` the path passes above the
       cusp: one equilibrium, sliding from the far branch back to the backbone
       (``tests/test_aero.py`` counts the equilibria every 0.5° of |β|).

    A decreasing sweep retraces 3 (no fold), keeps the far branch through 2 (it ends only at
    κ < 0) and drops to the backbone in 1 where σ passes 8/9: **down**. So each sign of β has
    exactly one loop, between down and up, with branches u ≈ 0 and u ≈ 0.75 … 1.1 (all on the
    side of larger |C_d|, never below the backbone); none where σ_max ≤ 2/3.

    Parameters
    ----------
    down, up : float
        |β| of the two jumps, rad, 0 < down < up.
    ramp : float
        Width of the phase-1 strength ramp, rad; phase 3 takes twice that.

    Returns
    -------
    tuple of 5 floats
        b0, b1, b2, bf, b3 in rad.
    """
    if not (0.0 < ramp and 0.0 < down < up):
        raise ValueError(f"hysteresis folds need 0 < down < up and ramp > 0, got down = {math.degrees(down):g} deg, "
                         f"up = {math.degrees(up):g} deg, ramp = {math.degrees(ramp):g} deg")
    b0 = down - ramp * _inverse_smoothstep(8.0 / 9.0)
    b1 = b0 + ramp
    if not (b0 > 0.0 and up > b1):
        raise ValueError(f"hysteresis folds: down = {math.degrees(down):g} deg needs the strength ramp to start at "
                         f"|beta| = {math.degrees(b0):.3g} deg > 0 and to end ({math.degrees(b1):.3g} deg) before "
                         f"up = {math.degrees(up):g} deg; use a smaller hyst_fold_ramp_deg or move the folds")
    b2 = b1 + (up - b1) / _inverse_smoothstep(_FOLD_MAX / HYST_REACH)
    bf = up + ramp / 3.0
    return b0, b1, b2, bf, bf + 2.0 * ramp


def _add_hysteresis(lag, r, dC, beta, a, g=None, amax=None):
    """``r += `` the constructed fold's eq. (6) terms (:func:`hysteresis_schedule`) in place, with
    ``g`` = τ₁/τ(|β|) or None (= 1); nothing where the lag has none or no |β| reaches b0."""
    if not lag._has_hyst:
        return
    (b0, b1, b2, bf, b3), k0h, k2h, k3h = lag._hyst
    if (float(a.max(initial=0.0)) if amax is None else amax) <= b0:
        return
    fall = 1.0 - smoothstep(a, bf, b3)
    fall *= lag.hyst_strength
    if g is not None:
        fall *= g
    sig = smoothstep(a, b0, b1)
    sig *= fall
    kap = smoothstep(a, b1, b2)
    kap *= fall
    kap *= k0h
    u = k3h * dC
    u += np.copysign(k2h, beta)
    u *= sig
    u *= dC
    u *= dC
    r += u
    r += np.copysign(kap, beta)


def _sideslip_terms(lag, beta, a, tau: bool, att: bool, band: bool, signed: bool = True, centred: bool = True):
    """The factors of eq. (6) that depend on β alone, for ``lag``'s ψ₁, ψ₂, τ ratio and band.

    Returns ``(g, W, sgW, sgcW, q)``: g = τ₁/τ(|β|), W = w(|β|) g, sgW = sign β W, sgcW = sgW c(|β|)
    and q = sign β ∫ smoothstep(|β|, ψ₁, ψ₂) (C_att's correction is C_β,att (ratio − 1) q); each
    None where not asked for or where no |β| of the batch reaches the term (g = 1, W = q = 0 there);
    ``signed`` (k2_b or k0_b ≠ 0) asks for sgW, ``centred`` (k0_b ≠ 0) for sgcW.
    Every lag with the same ψ₁, ψ₂, τ ratio and band (:attr:`NonlinearLag._shape`) gets the same
    numbers, so they are computed once per step for all of them (:class:`NonlinearLagSet`).
    """
    amax = float(a.max(initial=0.0))
    g = W = sgW = sgcW = q = None
    sg = None
    if (tau or att) and amax > lag.psi1:
        s = a - lag.psi1
        s *= lag._inv_d
        np.maximum(s, 0.0, out=s)
        np.minimum(s, 1.0, out=s)
        s2 = s * s
        if tau:
            S = 6.0 * s  # smoothstep: s³(10 − 15s + 6s²)
            S -= 15.0
            S *= s
            S += 10.0
            S *= s2
            S *= s
            S *= lag._dtau
            S += 1.0
            g = np.divide(1.0, S, out=S)
        if att:
            q = s - 3.0  # smoothstep_integral: (ψ₂ − ψ₁) s⁴ (5/2 − 3s + s²) + max(|β| − ψ₂, 0)
            q *= s
            q += 2.5
            q *= s2
            q *= s2
            q *= lag.psi2 - lag.psi1
            q += np.maximum(a - lag.psi2, 0.0)
            sg = np.sign(beta)
            q *= sg
    if band and amax > lag.band1 - lag.ramp:
        # w = smoothstep(|β|, b1 − ramp, b1) (1 − smoothstep(|β|, b2, b2 + ramp)): the ramps do not
        # overlap (b1 ≤ b2) and 1 − smoothstep(x) = smoothstep of the mirrored x, so w is one
        # smoothstep of the distance into the band, min(|β| − b1 + ramp, b2 + ramp − |β|)
        if lag.band1 <= lag.band2:
            W = np.subtract(lag.band2 + lag.ramp, a)
            np.minimum(W, a - (lag.band1 - lag.ramp), out=W)
            _smoothstep_unit(W, 1.0 / lag.ramp)
        else:
            W = lag.band_weight(beta)
        if g is not None:
            W *= g
        if signed:
            sgW = (np.sign(beta) if sg is None else sg) * W
            if centred:
                c = smoothstep(a, lag.band1, lag.band2)
                c *= -2.0
                c += 1.0
                sgcW = c
                sgcW *= sgW
    return g, W, sgW, sgcW, q


def _smoothstep_unit(x, scale):
    """:func:`smoothstep` (x, 0, 1/scale) in place on the array ``x`` (the same polynomial); returns ``x``."""
    x *= scale
    np.maximum(x, 0.0, out=x)
    np.minimum(x, 1.0, out=x)
    x2 = x * x
    t = 6.0 * x
    t -= 15.0
    t *= x
    t += 10.0
    t *= x2
    x *= t
    return x


class NonlinearLagSet:
    """Several :class:`NonlinearLag` evaluated together on one batch of sideslips.

    The factors that depend on β alone (|β|, β², τ₁/τ(|β|), the band weights, the C_att
    integral) are computed once for all lags that share ψ₁, ψ₂, the τ ratio and the band, then
    each lag's own terms: the same operations as :meth:`NonlinearLag.evaluate`, so the same
    numbers (``tests/test_step_equivalence.py`` compares them bit for bit).
    """

    def __init__(self, lags):
        self.lags = tuple(lags)
        bad = [type(g).__name__ for g in self.lags if not isinstance(g, NonlinearLag)]
        if bad:
            raise TypeError(f"NonlinearLagSet evaluates NonlinearLag instances (eq. 6), got {', '.join(bad)}: "
                            "an aerodynamic model's nonlinear_lags() must return NonlinearLag")
        groups = {}
        for j, g in enumerate(self.lags):
            groups.setdefault(g._shape, []).append(j)
        self._groups = [(self.lags[js[0]], js, any(self.lags[j]._fig7_tau for j in js),
                         any(self.lags[j]._fig7_att for j in js), any(self.lags[j]._has_band for j in js),
                         any(self.lags[j].k0_band != 0.0 or self.lags[j].k2_band != 0.0 for j in js),
                         any(self.lags[j].k0_band != 0.0 for j in js))
                        for js in groups.values()]
        self.has_attached_correction = any(g._fig7_att and g.att_beta != 0.0 for g in self.lags)
        self._fused = self._fusion()

    def _fusion(self):
        """Constants of the fused evaluation (:meth:`_rates_fused`), or None where it does not apply:
        it needs one group (every lag with the same ψ₁, ψ₂, τ ratio and band) and one static
        vortex shape (the same c₃ and saturation s), as the aircraft tables give.

        Scalars are kept as 0-d arrays: NumPy converts a Python float operand on every call, which
        for N ~ 10³ costs a third of the call."""
        lags = self.lags
        if len(self._groups) != 1 or len({(g.cubic, g.sat) for g in lags}) != 1:
            return None
        first = lags[0]
        if first.band1 > first.band2:
            return None
        c = lambda v: np.array(float(v))  # noqa: E731
        L = len(lags)
        hyst = {}
        for j, g in enumerate(lags):
            if g._has_hyst:
                (b0, b1, b2, bf, b3), k0h, k2h, k3h = g._hyst
                # the three smoothsteps of _add_hysteresis, one row each: S(|β|; bf, b3), S(b0, b1), S(b1, b2)
                hyst[j] = (b0, (bf, b0, b1), (b3 - bf, b1 - b0, b2 - b1), c(k0h), c(k2h), c(k3h), c(g.hyst_strength))
        return {"scale": [c(g._bd_sat if g._has_sat else g.beta_d) for g in lags],
                "tau1": [g.tau1 for g in lags],
                "att": [(j, c(g._att_gain)) for j, g in enumerate(lags) if g._fig7_att and g.att_beta != 0.0],
                "poly": [(c(g.k0), c(g.k2), c(g.k3), c(g.k3_band)) for g in lags],
                "hyst": hyst, "L": L,
                # rows of the stacked |β| terms (see _rates_fused): Fig. 7's s (L + 1 times), then the band's w
                "unit": [first._inv_d] * (L + 1) + [1.0 / first.ramp],
                "c1": [1.0] + [6.0] * (L + 1), "c2": [-3.0] + [-15.0] * (L + 1), "c3": [2.5] + [10.0] * (L + 1),
                "psi1": c(first.psi1), "psi2": c(first.psi2), "b2r": c(first.band2 + first.ramp),
                "b1r": c(first.band1 - first.ramp), "dpsi": c(first.psi2 - first.psi1), "dtau": c(first._dtau),
                "cubic": c(first.cubic), "sat": c(first.sat), "zero": c(0.0), "one": c(1.0),
                "six": c(6.0), "fifteen": c(15.0), "ten": c(10.0)}

    def _workspace(self, n_rows: int) -> dict:
        """Buffers for :meth:`_rates_fused` on ``n_rows`` rows, with its row-wise constants written out
        (NumPy's broadcasting of a column against a (k, N) array is several times slower than an
        operation on two arrays of one shape). Nothing in them carries over between calls."""
        f, N = self._fused, n_rows
        L = len(self.lags)
        full = lambda v: np.repeat(np.array(v, dtype=float)[:, None], N, axis=1)  # noqa: E731
        ws = {"V": np.empty((L + 4, N)), "U2": np.empty((L + 2, N)), "Y": np.empty((L + 2, N)),
              "phi": np.empty(N), "dC": np.empty((L, N)), "r": np.empty((L, N)), "t": np.empty(N),
              "t2": np.empty(N), "corr": np.empty((L, N)), "sg": np.empty(N), "abs": np.empty(N),
              "stiff_abs": np.empty((L, N)), "lam": np.empty((L, N))}
        if f is not None:
            ws.update(unit=full(f["unit"]), c1=full(f["c1"]), c2=full(f["c2"]), c3=full(f["c3"]),
                      tau1=full(f["tau1"]))
            if f["hyst"]:
                ws.update(H=np.empty((3, N)), H2=np.empty((3, N)), H3=np.empty((3, N)))
                for j, h in f["hyst"].items():
                    ws[("hyst", j)] = (full(h[1]), full(h[2]))
        return ws

    def rates_into(self, beta, cd, out, scale: float = 1.0, abs_beta=None, abs_max=None, return_dC: bool = False,
                   workspace=None, corr_out=None):
        """dC_d/dt̂ / ``scale`` of every lag into ``out[:, j]``; returns C_att's nonlinear part per lag.

        Parameters
        ----------
        beta : (N,) array
            Sideslip, rad.
        cd : (N, L) array
            The lag states (any view; columns are read one at a time).
        out : (N, L) array
            Receives the rates (a view into the dynamics' ẋ is fine).
        scale : float
            Divides the rates (b/2V in s, for rates per s).

        abs_beta : (N,) array, optional
            |β|, if at hand.
        abs_max : float, optional
            max |β| of the batch (with ``abs_beta``), if at hand.

        return_dC : bool
            Also return ΔC = C_st − C_att − C_d, (L, N), each lag's distance from its static curve
            (what sets the stiffness of the lag rows, :meth:`stiffness_bound`).
        workspace : dict, optional
            Buffers from :meth:`_workspace` for ``len(beta)`` rows, owned by the caller (the
            :class:`~highalpha_env.dynamics.Stepper`): the returned arrays are then views into
            it, valid until its next use. Default: fresh buffers, nothing shared.
        corr_out : list, optional
            Per lag, an (N,) array (or None) to hold its C_att correction (the returned arrays are
            then these).

        Returns
        -------
        list or (list, (L, N) array)
            Per lag, C_att(β) − C_β,att β (the Fig. 7 correction, (N,)) or None where it is zero;
            with ``return_dC``, also ΔC.
        """
        a = np.abs(beta) if abs_beta is None else abs_beta
        if self._fused is not None:
            corr, dC = self._rates_fused(beta, a, cd, out, scale, abs_max, workspace, corr_out)
            return (corr, dC) if return_dC else corr
        bb = beta * beta
        corr = [None] * len(self.lags)
        dCs = np.empty((len(self.lags), len(beta))) if return_dC else None
        for first, js, tau, att, band, signed, centred in self._groups:
            t = _sideslip_terms(first, beta, a, tau, att, band, signed, centred)
            for j in js:
                g = self.lags[j]
                dC = g.static_delta(beta, bb)
                dC -= cd[:, j]
                if dCs is not None:
                    dCs[j] = dC
                rj = g._rate(dC, t)
                _add_hysteresis(g, rj, dC, beta, a, t[0])
                np.divide(rj, scale, out=out[:, j])
                if g._fig7_att and g.att_beta != 0.0 and t[4] is not None:
                    corr[j] = (g._att_gain * t[4] if corr_out is None or corr_out[j] is None
                               else np.multiply(t[4], g._att_gain, out=corr_out[j]))
        return (corr, dCs) if return_dC else corr

    def stiffness_bound(self, dC, scale: float = 1.0, workspace=None) -> np.ndarray:
        """An upper bound of |∂(dC_d/dt)/∂C_d| per lag and row, 1/s, from ΔC (L, N).

        From eq. (6), ∂(dC_d/dt̂)/∂C_d = −(g/τ₁ + 2 k2,eff ΔC + 3 k3,eff ΔC²) with g = τ₁/τ(|β|),
        k2,eff = k2 + g w sign β k2_b + (the fold's k2) and k3,eff likewise (module docstring,
        :func:`hysteresis_schedule`). With 0 ≤ w ≤ 1, the fold's weights ≤ σ_max and g ≤ g_max =
        max(1, 1/τ ratio), its modulus is at most (g_max/τ₁ + 2 (|k2| + g_max (|k2_b| + σ_max k2_h))|ΔC|
        + 3 (|k3| + g_max (|k3_b| + σ_max k3_h)) ΔC²)/scale
        (``scale`` = b/2V, s, for 1/s). This is the eigenvalue of the lag row alone: the rows
        are the stiff part of the system (the rigid-body modes are ≤ a few 1/s).

        ``workspace`` (:meth:`_workspace`, for ``dC.shape[1]`` rows): the result is then one of its
        buffers, valid until its next use. Default: a new array.
        """
        c = self._stiffness_coeffs
        if workspace is None:
            a = np.abs(dC)
            lam = c[2] * a
            lam += c[1]
            lam *= a
            lam += c[0]
            lam /= scale
            return lam
        full = workspace.get("stiff")
        if full is None:  # the coefficients written out over the rows (no broadcasting, as _workspace)
            full = workspace["stiff"] = tuple(np.repeat(v, dC.shape[1], axis=1) for v in c)
        a = np.abs(dC, out=workspace["stiff_abs"])
        lam = np.multiply(a, full[2], out=workspace["lam"])
        lam += full[1]
        lam *= a
        lam += full[0]
        lam /= np.array(scale)
        return lam

    @property
    def _stiffness_coeffs(self):
        cached = getattr(self, "_stiff_c", None)
        if cached is None:
            col = lambda v: np.array(v, dtype=float)[:, None]  # noqa: E731
            gmax = [max(1.0, 1.0 / g.tau_ratio) for g in self.lags]
            # the constructed fold's k2, k3 (weights ≤ σ_max g_max) add to the band's
            hk = [(g.hyst_strength * g._hyst[2], g.hyst_strength * g._hyst[3]) if g._has_hyst else (0.0, 0.0)
                  for g in self.lags]
            cached = (col([gm / g.tau1 for gm, g in zip(gmax, self.lags)]),
                      col([2.0 * (abs(g.k2) + gm * (abs(g.k2_band) + h[0])) for gm, g, h in zip(gmax, self.lags, hk)]),
                      col([3.0 * (abs(g.k3) + gm * (abs(g.k3_band) + h[1])) for gm, g, h in zip(gmax, self.lags, hk)]))
            self._stiff_c = cached
        return cached

    def _rates_fused(self, beta, a, cd, out, scale, amax=None, ws=None, corr_out=None):
        """:meth:`rates_into` in few NumPy calls on the buffers ``ws`` (:meth:`_workspace`; None: fresh
        ones), with every element computed by the same operations in the same order as
        :meth:`NonlinearLag.evaluate` (so the same numbers, bit for bit).

        For N ~ 10³ a NumPy call costs about 0.7 µs whatever it does and 0.1 µs per 10³ elements,
        so the count of calls is the cost (4 evaluations per RK4 step). Hence the stacking, which
        leaves each element's operations as they are: the |β| rows V = [s (L + 1 times), w,
        |β| − ψ₂, ·] with Fig. 7's s = (|β| − ψ₁)/(ψ₂ − ψ₁) and the band's distance w, and then the
        C_att integral, τ's smoothstep (once per lag) and the band's as one Horner chain
        Y = [((s − 3)s + 2.5)s² s², ((6s − 15)s + 10)s² s (L times), ((6w − 15)w + 10)w² w]; the
        static vortex part tanh((β + c₃β³)/s) once for all lags (they share c₃ and s); the lag rows
        as one (L, N) array; a fold's three smoothsteps as one (3, N) array. Rows that a batch does
        not need (no |β| past ψ₁ or into the band) are computed and not used."""
        first, f = self.lags[0], self._fused
        if ws is None:
            ws = self._workspace(len(a))
        _, _, tau, att, band, signed, centred = self._groups[0]
        amax = float(a.max(initial=0.0)) if amax is None else amax
        tau, att = tau and amax > first.psi1, att and amax > first.psi1  # (else g = 1, q = 0: left out)
        band = band and amax > first.band1 - first.ramp
        L = f["L"]
        g = g_rows = W = sgW = sgcW = q = None
        mul = np.multiply
        if tau or att or band:
            V = ws["V"]
            np.subtract(a, f["psi1"], out=V[:L + 1])
            w = np.subtract(f["b2r"], a, out=V[L + 1])  # the distance into the band (see _sideslip_terms)
            np.minimum(w, np.subtract(a, f["b1r"], out=V[L + 3]), out=w)
            np.subtract(a, f["psi2"], out=V[L + 2])
            U = V[:L + 2]
            U *= ws["unit"]
            np.maximum(V[:L + 3], f["zero"], out=V[:L + 3])  # (row L + 2: max(|β| − ψ₂, 0))
            np.minimum(U, f["one"], out=U)
            U2 = mul(U, U, out=ws["U2"])
            Y = mul(U, ws["c1"], out=ws["Y"])  # smoothstep_integral's s⁴(5/2 − 3s + s²) and smoothstep's
            Y += ws["c2"]  # s³(10 − 15s + 6s²), as _sideslip_terms
            Y *= U
            Y += ws["c3"]
            Y *= U2
            Y[0] *= U2[0]
            mul(Y[1:], U[1:], out=Y[1:])
            if tau:
                g_rows = Y[1:L + 1]
                g_rows *= f["dtau"]
                g_rows += f["one"]
                np.divide(f["one"], g_rows, out=g_rows)
                g = g_rows[0]
            if att:
                q = Y[0]
                q *= f["dpsi"]
                q += V[L + 2]
                np.copysign(q, beta, out=q)  # = q sign β: q ≥ 0
            if band:
                W = Y[L + 1]
                if g is not None:
                    W *= g
                if signed:
                    sgW = np.sign(beta, out=ws["sg"])
                    sgW *= W
                    if centred:
                        c = smoothstep(a, first.band1, first.band2)
                        c *= -2.0
                        c += 1.0
                        sgcW = c
                        sgcW *= sgW
        phi = mul(beta, beta, out=ws["phi"])  # static_delta, shared: the same c₃ and s for every lag
        phi *= f["cubic"]
        phi += f["one"]
        phi *= beta
        if first._has_sat:
            phi /= f["sat"]
            np.tanh(phi, out=phi)
        dC = ws["dC"]  # (L, N): ΔC = C_st − C_att − C_d per lag
        for j in range(L):
            mul(phi, f["scale"][j], out=dC[j])
        dC -= cd.T
        r = ws["r"]
        if g is None:
            np.divide(dC, ws["tau1"], out=r)
        else:
            mul(dC, g_rows, out=r)
            r /= ws["tau1"]
        t = ws["t"]
        for j, lag in enumerate(self.lags):
            rj, dj = r[j], dC[j]
            k0, k2, k3, k3b = f["poly"][j]
            # _add_polynomial's terms, in its order
            if lag._has_k0:
                rj += k0
            if lag._has_k2:
                mul(dj, k2, out=t)
                t *= dj
                rj += t
            if lag._has_k3:
                mul(dj, k3, out=t)
                t *= dj
                t *= dj
                rj += t
            if lag._has_band and W is not None:
                if lag.k0_band != 0.0:
                    rj += lag.k0_band * sgcW
                mul(W, k3b, out=t)
                t *= dj
                if lag.k2_band != 0.0:
                    t += lag.k2_band * sgW
                t *= dj
                t *= dj
                rj += t
            if j in f["hyst"]:
                self._fold_into(rj, dj, beta, a, g, amax, f["hyst"][j], ws[("hyst", j)], ws, f)
        np.divide(r.T, scale, out=out)
        corr = [None] * L
        if q is not None:
            for j, gain in f["att"]:
                dst = ws["corr"][j] if corr_out is None or corr_out[j] is None else corr_out[j]
                corr[j] = mul(q, gain, out=dst)
        return corr, dC

    @staticmethod
    def _fold_into(r, dC, beta, a, g, amax, consts, rows, ws, f):
        """:func:`_add_hysteresis` with its three smoothsteps as one (3, N) array (the same numbers)."""
        b0, _, _, k0h, k2h, k3h, strength = consts
        if amax <= b0:
            return
        x0, width = rows
        H = np.subtract(a, x0, out=ws["H"])  # smoothstep: s = clip((x − x0)/(x1 − x0)), s³ (10 + s(6s − 15))
        H /= width
        np.maximum(H, f["zero"], out=H)
        np.minimum(H, f["one"], out=H)
        T = np.multiply(H, f["six"], out=ws["H2"])
        T -= f["fifteen"]
        T *= H
        T += f["ten"]
        C = np.multiply(H, H, out=ws["H3"])
        C *= H
        C *= T  # [S(|β|; bf, b3), S(b0, b1), S(b1, b2)]
        fall = np.subtract(f["one"], C[0], out=C[0])
        fall *= strength
        if g is not None:
            fall *= g
        sig = C[1]
        sig *= fall
        kap = C[2]
        kap *= fall
        kap *= k0h
        u = np.multiply(dC, k3h, out=ws["t"])
        u += np.copysign(k2h, beta, out=ws["t2"])
        u *= sig
        u *= dC
        u *= dC
        r += u
        r += np.copysign(kap, beta, out=kap)


class AeroModel:
    """Base of every aerodynamic model; subclasses implement :meth:`linear`.

    Attributes
    ----------
    name : str
        ``"unsteady"``, ``"derivative"``, ``"nonlinear"`` or a fitted model's name.
    is_nonlinear : bool
        Whether :meth:`nonlinear_lags` describes the lag states (eq. 6) instead of
        :meth:`linear`'s lags.
    """

    name = "aero"
    is_nonlinear = False
    k = None
    #: Version of the model's equations, recorded in every trained policy's JSON (with a hash of
    #: the aircraft parameters the model reads) so that a policy trained on older equations is
    #: recognised as stale. Bump it in the subclass whenever its equations or their integration change.
    PLANT_VERSION = 1

    def __init__(self, aircraft: Aircraft):
        self.aircraft = aircraft

    def linear(self, alpha_deg: float) -> LinearAero:  # pragma: no cover - abstract
        raise NotImplementedError

    def nonlinear_lags(self, alpha_deg: float) -> tuple:
        raise TypeError(f"the {self.name} model is linear")

    def beta_max(self) -> float:
        """Largest |β| (rad) for which the model is defined; inf for linear models."""
        return math.inf

    def __repr__(self):
        k = f", k={self.k}" if self.k is not None else ""
        return f"{type(self).__name__}({self.aircraft.name}{k})"


def _attached(ac: Aircraft, a: float) -> dict:
    t = ac.table
    return {
        "Cy": {"beta": t("Cy_beta", a), "p": t("Cy_p", a), "r": t("Cy_r", a), "da": t("Cy_da", a)},
        "Cl": {"beta": t("Cl_beta_att", a), "p": t("Cl_p_att", a), "r": t("Cl_r_att", a),
               "da": t("Cl_da", a)},
        "Cn": {"beta": t("Cn_beta_att", a), "p": t("Cn_p_att", a), "r": t("Cn_r_att", a),
               "da": t("Cn_da", a)},
    }


class UnsteadyModel(AeroModel):
    """Eq. (10)–(11): attached-flow derivatives plus lag states C_l,d and C_n,d."""

    name = "unsteady"

    def linear(self, alpha_deg: float) -> LinearAero:
        ac = self.aircraft
        a = ac.check_alpha(alpha_deg)
        lags = (Lag("Cl", ac.table("Cl_beta_d", a), ac.table("tau_l", a)),
                Lag("Cn", ac.table("Cn_beta_d", a), ac.table("tau_n", a)))
        return LinearAero(a, _attached(ac, a), lags)


def forced_oscillation_derivatives(lin: LinearAero, k: float) -> dict:
    """Derivatives a forced-oscillation test at reduced frequency k measures (module docstring).

    Parameters
    ----------
    lin : LinearAero
        An unsteady (lagged) linear model at α0.
    k : float
        Reduced frequency ωb/2V, > 0.

    Returns
    -------
    dict
        ``derivs[c][v]`` like :class:`LinearAero` (per rad), with the lags folded in.
    """
    k = check_k(k)
    sa, ca = math.sin(math.radians(lin.alpha_deg)), math.cos(math.radians(lin.alpha_deg))
    d = {c: dict(v) for c, v in lin.derivs.items()}
    for g in lin.lags:
        f = 1.0 / (1.0 + (g.tau * k) ** 2)
        d[g.coefficient]["beta"] += g.beta_d * f
        d[g.coefficient]["p"] -= g.tau * g.beta_d * sa * f
        d[g.coefficient]["r"] += g.tau * g.beta_d * ca * f
    return d


def check_k(k) -> float:
    try:
        kf = float(k)
    except (TypeError, ValueError):
        raise ValueError(f"reduced frequency k = {k!r} must be a number > 0") from None
    if not (kf > 0 and math.isfinite(kf)):
        raise ValueError(f"reduced frequency k = {k!r} must be finite and > 0 (paper: 0.026..0.07)")
    return kf


class DerivativeModel(AeroModel):
    """Eq. (9): conventional derivatives at reduced frequency k, computed from the unsteady model."""

    name = "derivative"

    def __init__(self, aircraft: Aircraft, k: float = DEFAULT_K, base: AeroModel | None = None):
        super().__init__(aircraft)
        self.k = check_k(k)
        self.base = base if base is not None else UnsteadyModel(aircraft)

    def linear(self, alpha_deg: float) -> LinearAero:
        lin = self.base.linear(alpha_deg)
        return LinearAero(lin.alpha_deg, forced_oscillation_derivatives(lin, self.k), ())


class NonlinearModel(UnsteadyModel):
    """Eq. (6) and (15): nonlinear static vortex contribution, τ(|β|) and k0…k3.

    :meth:`linear` returns the linearisation at β = 0, which is the unsteady model.
    """

    name = "nonlinear"
    is_nonlinear = True
    #: 2: RK4 sub-stepped where the lag rows are stiff, the large-bank kinematics
    #: ((g/V) cos α0 sin φ in β̇, φ̇ = p + r cos φ tan α0) and the C_l lag's hysteresis built from
    #: the fold (hysteresis_schedule) replaced the single RK4 step, the small-angle kinematics and
    #: the tabulated k0/k2/k3 of version 1.
    PLANT_VERSION = 2

    def nonlinear_lags(self, alpha_deg: float) -> tuple:
        ac, nl = self.aircraft, self.aircraft.nonlinear
        a = ac.check_alpha(alpha_deg)
        t = ac.table
        hyst = dict(hyst_down=math.radians(nl["hyst_fold_down_deg"]), hyst_up=math.radians(nl["hyst_fold_up_deg"]),
                    hyst_ramp=math.radians(nl["hyst_fold_ramp_deg"]))
        edges = hysteresis_schedule(hyst["hyst_down"], hyst["hyst_up"], hyst["hyst_ramp"])
        if max(edges) > self.beta_max():
            raise ValueError(
                f"{ac.source}: [nonlinear] the hysteresis folds at {nl['hyst_fold_down_deg']:g}/{nl['hyst_fold_up_deg']:g} "
                f"deg with ramps of {nl['hyst_fold_ramp_deg']:g} deg need |beta| up to {math.degrees(max(edges)):.3g} "
                f"deg, beyond beta_max_deg = {nl['beta_max_deg']:g}: move the folds down or narrow the ramps")
        common = dict(tau_ratio=nl["tau_ratio"], psi1=math.radians(nl["tau_psi1_deg"]),
                      psi2=math.radians(nl["tau_psi2_deg"]), k0=nl["k0"], k2=nl["k2"], k3=nl["k3"],
                      band1=math.radians(nl["hyst_beta1_deg"]), band2=math.radians(nl["hyst_beta2_deg"]),
                      ramp=math.radians(nl["hyst_ramp_deg"]))
        return (NonlinearLag("Cl", t("Cl_beta_d", a), t("Cl_d_cubic", a), t("tau_l", a),
                             sat=math.radians(t("Cl_d_sat_deg", a)), att_beta=t("Cl_beta_att", a),
                             att_ratio=nl["Cl_att_ratio"], k0_band=t("Cl_k0", a), k2_band=t("Cl_k2", a),
                             k3_band=t("Cl_k3", a), hyst_strength=t("Cl_hyst_strength", a),
                             hyst_height=t("Cl_hyst_height", a), **hyst, **common),
                NonlinearLag("Cn", t("Cn_beta_d", a), t("Cn_d_cubic", a), t("tau_n", a),
                             sat=math.radians(t("Cn_d_sat_deg", a)), att_beta=t("Cn_beta_att", a),
                             **common))

    def beta_max(self) -> float:
        return math.radians(self.aircraft.nonlinear["beta_max_deg"])


class QuasiSteadyModel(AeroModel):
    """Linear quasi-steady derivatives of a tabulated aircraft (``aero = "tables"``, e.g. the F-16).

    C = C_β β + C_p p̂ + C_r r̂ + C_δa δa + C_δr δr with the aircraft's columns ``C*_beta`` …
    ``C*_dr`` at α0 (static tables and rotary-damping tables at β = 0, no lag states; see
    :mod:`highalpha_env.aero_tables`). With no lag, eq. (9)'s forced-oscillation derivatives do
    not depend on k: this is the derivative view at every k. ``derivs[c]["dr"]`` (rudder) makes
    the dynamics' yaw-effector input column the rudder instead of the thrust vector.
    """

    name = "quasi-steady"

    def linear(self, alpha_deg: float) -> LinearAero:
        ac = self.aircraft
        a = ac.check_alpha(alpha_deg)
        t = ac.table
        derivs = {c: {v: t(f"{c}_{v}", a) for v in ("beta", "p", "r", "da", "dr")} for c in COEFFICIENTS}
        return LinearAero(a, derivs, ())


def make_aero(aircraft: Aircraft | None = None, model: str = "unsteady", k: float | None = None) -> AeroModel:
    """Build one of the three views of the aircraft's aerodynamic database.

    Parameters
    ----------
    aircraft : Aircraft, optional
        Defaults to the packaged ``delta65``.
    model : {"unsteady", "derivative", "nonlinear"}
    k : float, optional
        Reduced frequency for the derivative model (default 0.046); not allowed otherwise.
        A tabulated (quasi-steady) aircraft gives :class:`QuasiSteadyModel` for ``"unsteady"`` and
        ``"derivative"`` and refuses ``k`` and ``"nonlinear"`` (see :mod:`highalpha_env.aero_tables`).
    """
    aircraft = aircraft if aircraft is not None else Aircraft.load()
    if aircraft.aero_kind == "tables":  # quasi-steady tables (the F-16): one linear view, no lag, no k
        if model not in MODELS:
            raise ValueError(f"unknown aerodynamic model {model!r}; allowed: {', '.join(MODELS)}")
        if model == "nonlinear":
            raise ValueError(f"{aircraft.name} is a quasi-steady table model: its nonlinear view (static tables "
                             "in beta) is highalpha_env.aero_tables.QuasiSteadyTables, which the dynamics do not "
                             "integrate; use model 'unsteady' or 'derivative' (both its linearisation at beta = 0)")
        if k is not None:
            raise ValueError(f"{aircraft.name} is quasi-steady (tables without lag states): its derivatives do "
                             f"not depend on the reduced frequency, so k = {k} would have no effect; omit k")
        return QuasiSteadyModel(aircraft)
    if model == "unsteady":
        cls = UnsteadyModel
    elif model == "nonlinear":
        cls = NonlinearModel
    elif model == "derivative":
        return DerivativeModel(aircraft, DEFAULT_K if k is None else k)
    else:
        raise ValueError(f"unknown aerodynamic model {model!r}; allowed: {', '.join(MODELS)}")
    if k is not None:
        raise ValueError(f"k applies to the derivative model only, not to {model!r}")
    return cls(aircraft)
