"""Aerodynamic models: one database, three views.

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
``nonlinear`` (eq. 6, 15)
    The lag states follow eq. (6): dC_d/dt̂ = k0 + k1 ΔC + k2 ΔC² + k3 ΔC³ with
    ΔC = C_st(α0, β) − C_att(α0, β) − C_d, where the vortex part of the static curve is
    C_st − C_att = C_β,d (β + c₃ β³) (odd, steepening with |β|: the tables' ``C*_d_cubic``) and
    k1 = 1/τ(|β|) with τ(|β|) of Fig. 7 (τ₁ up to ψ₁, smoothly to τ₂ = ratio·τ₁ at ψ₂, τ₂ beyond).
    With k0 = k2 = 0 its linearisation at β = 0 is exactly the unsteady model.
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


@dataclass(frozen=True)
class NonlinearLag:
    """Eq. (6) for one lag state, with the static vortex part C_β,d (β + c₃β³) and τ(|β|) of Fig. 7."""

    coefficient: str
    beta_d: float  # per rad
    cubic: float  # c₃, 1/rad²
    tau1: float  # t̂, small-amplitude value (the unsteady model's τ)
    tau_ratio: float  # τ₂/τ₁ at large sideslip
    psi1: float  # rad, τ starts to change
    psi2: float  # rad, τ reaches τ₂
    k0: float
    k2: float
    k3: float

    def __post_init__(self):
        # constants of tau() and the terms of rate_hat() that are present: the same numbers in
        # fewer NumPy calls (not fields: ==, repr and replace() are unaffected)
        for name, value in (("_dpsi", self.psi2 - self.psi1), ("_dtau", self.tau_ratio - 1.0),
                            ("_has_k0", bool(np.any(self.k0 != 0.0))), ("_has_k2", bool(np.any(self.k2 != 0.0))),
                            ("_has_k3", bool(np.any(self.k3 != 0.0)))):
            object.__setattr__(self, name, value)

    def static_delta(self, beta):
        """C_st − C_att: vortex contribution to the static curve, for β in rad."""
        return self.beta_d * beta * (1.0 + self.cubic * beta * beta)

    def tau(self, beta):
        """τ(|β|) of Fig. 7, in t̂: τ₁ up to ψ₁, τ₂ beyond ψ₂.

        Fig. 7 draws a straight line between ψ₁ and ψ₂; here the quintic smoothstep
        s³(10 − 15s + 6s²) joins them with continuous first and second derivatives, so the
        right-hand side stays smooth enough for RK4 to keep its fourth order.
        """
        s = np.maximum((np.abs(beta) - self.psi1) / self._dpsi, 0.0)
        s = np.minimum(s, 1.0)  # s in [0, 1]; np.clip's wrapper alone costs more than both
        return self.tau1 * (1.0 + self._dtau * s * s * s * (10.0 + s * (6.0 * s - 15.0)))

    def rate_hat(self, beta, Cd):
        """dC_d/dt̂ of eq. (6).

        k0 + ΔC/τ + k2 ΔC² + k3 ΔC³, summed in that order; a term whose coefficient is 0 is
        left out (adding it would add exactly zero).
        """
        dC = self.static_delta(beta) - Cd
        r = dC / self.tau(beta)
        if self._has_k0:
            r = self.k0 + r
        if self._has_k2:
            r = r + self.k2 * dC * dC
        if self._has_k3:
            r = r + self.k3 * dC * dC * dC
        return r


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

    def nonlinear_lags(self, alpha_deg: float) -> tuple:
        ac, nl = self.aircraft, self.aircraft.nonlinear
        a = ac.check_alpha(alpha_deg)
        common = dict(tau_ratio=nl["tau_ratio"], psi1=math.radians(nl["tau_psi1_deg"]),
                      psi2=math.radians(nl["tau_psi2_deg"]), k0=nl["k0"], k2=nl["k2"], k3=nl["k3"])
        return (NonlinearLag("Cl", ac.table("Cl_beta_d", a), ac.table("Cl_d_cubic", a),
                             ac.table("tau_l", a), **common),
                NonlinearLag("Cn", ac.table("Cn_beta_d", a), ac.table("Cn_d_cubic", a),
                             ac.table("tau_n", a), **common))

    def beta_max(self) -> float:
        return math.radians(self.aircraft.nonlinear["beta_max_deg"])


def make_aero(aircraft: Aircraft | None = None, model: str = "unsteady", k: float | None = None) -> AeroModel:
    """Build one of the three views of the aircraft's aerodynamic database.

    Parameters
    ----------
    aircraft : Aircraft, optional
        Defaults to the packaged ``delta65``.
    model : {"unsteady", "derivative", "nonlinear"}
    k : float, optional
        Reduced frequency for the derivative model (default 0.046); not allowed otherwise.
    """
    aircraft = aircraft if aircraft is not None else Aircraft.load()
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
