"""Eigenvalues of the linear lateral/directional models with mode labels (the paper's Fig. 9).

Labels come from participation factors p_ik = |w_ik v_ik| (left eigenvector w, right
eigenvector v, Verriest/Pérez-Arriaga): each eigenvalue is assigned to the state it
participates most in, by a one-to-one assignment (Hungarian) between eigenvalues and the
state "slots" below; a conjugate pair takes the label of its better-participating member.

======== =================== ==========================================
slot      states               label
======== =================== ==========================================
β, r      sideslip and yaw     ``dutch_roll`` (a real pair if it split)
p         roll rate            ``roll``
φ         bank angle           ``spiral``
C_l,d     rolling-moment lag   ``lag_Cl``
C_n,d     yawing-moment lag    ``lag_Cn``
======== =================== ==========================================
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig
from scipy.optimize import linear_sum_assignment

from ..aero import make_aero
from ..aircraft import Aircraft
from ..dynamics import LateralDynamics

_LABEL = {"beta": "dutch_roll", "r": "dutch_roll", "p": "roll", "phi": "spiral",
          "Cl_d": "lag_Cl", "Cn_d": "lag_Cn"}


def participation(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and participation factors of A.

    Returns
    -------
    lam : (n,) complex array, 1/s
    P : (n, n) array
        ``P[i, k]`` participation of state i in eigenvalue k, columns summing to 1.
    """
    lam, W, V = eig(A, left=True, right=True)
    P = np.abs(W.conj() * V)
    P /= P.sum(axis=0, keepdims=True)
    return lam, P


def label_modes(A: np.ndarray, state_names) -> list[dict]:
    """Eigenvalues of A with mode labels, ordered by mode then real part.

    The Dutch roll is the complex pair with the largest rigid-body participation (β, p, r, φ
    share > 1/2); at high α it is a coupled roll–yaw oscillation, so roll participation does
    not disqualify it. It takes the β and r slots; the other eigenvalues are assigned to the
    remaining slots by participation (module docstring). Without such a pair (the derivative
    model at α0 ≥ 30°) the β and r slots name a split, aperiodic ``dutch_roll``.

    Returns
    -------
    list of dict
        One entry per eigenvalue: ``name``, ``re`` and ``im`` (1/s), ``omega_n`` (rad/s),
        ``zeta`` (damping ratio; for a real eigenvalue ±1) and ``participation`` (state → share).
    """
    lam, P = participation(A)
    state_names = list(state_names)
    rigid = [state_names.index(s) for s in ("beta", "p", "r", "phi")]
    names = np.empty(len(lam), dtype=object)
    slots = list(range(len(state_names)))
    pairs = [i for i in range(len(lam)) if lam[i].imag > 1e-9 and P[rigid, i].sum() > 0.5]
    if pairs:
        i = max(pairs, key=lambda j: (P[rigid, j].sum(), abs(lam[j].imag)))
        j = int(np.argmin(np.abs(lam - lam[i].conj())))
        names[i] = names[j] = "dutch_roll"
        slots = [s for s in slots if state_names[s] not in ("beta", "r")]
    free = [i for i in range(len(lam)) if names[i] is None]
    rows, cols = linear_sum_assignment(-P[np.ix_(slots, free)].T)
    col_of = {}
    for r_, c_ in zip(rows, cols):
        names[free[r_]] = _LABEL.get(state_names[slots[c_]], state_names[slots[c_]])
        col_of[free[r_]] = slots[c_]
    # a conjugate pair is one mode: give both the label of the member that participates more
    for i in free:
        if lam[i].imag > 1e-9:
            j = int(np.argmin(np.abs(lam - lam[i].conj())))
            best = i if P[col_of[i], i] >= P[col_of[j], j] else j
            names[i] = names[j] = names[best]
    out = []
    for i in range(len(lam)):
        wn = float(abs(lam[i]))
        out.append({"name": str(names[i]), "re": float(lam[i].real), "im": float(lam[i].imag),
                    "omega_n": wn, "zeta": float(-lam[i].real / wn) if wn > 0 else 1.0,
                    "participation": {s: float(P[k, i]) for k, s in enumerate(state_names)}})
    order = ["dutch_roll", "roll", "spiral", "lag_Cl", "lag_Cn"]
    out.sort(key=lambda m: (order.index(m["name"]) if m["name"] in order else 99, m["re"], -m["im"]))
    return out


def modes_case(alpha_deg: float, model: str = "unsteady", k: float | None = None,
               aircraft: Aircraft | None = None, aero=None) -> dict:
    """One case of ``highalpha modes``: eigenvalues and labelled modes at α0.

    Parameters
    ----------
    alpha_deg : float
        Trim angle of attack, deg.
    model : str
        ``"unsteady"``, ``"derivative"`` or ``"nonlinear"`` (its linearisation at β = 0).
    k : float, optional
        Reduced frequency for the derivative model.
    aero : AeroModel, optional
        Use this model (e.g. one fitted by sysid) instead of building one by name.

    Returns
    -------
    dict
        ``{"alpha", "model", "k", "eigenvalues": [[re, im], ...], "modes": [...]}``;
        ``modes`` lists a conjugate pair once (im > 0).
    """
    if aero is None:
        aero = make_aero(aircraft, model, k)
    dyn = LateralDynamics(aero=aero, alpha_deg=alpha_deg)
    modes = label_modes(dyn.A, dyn.state_names)
    eig_sorted = sorted(((m["re"], m["im"]) for m in modes), key=lambda z: (z[0], -z[1]))
    return {"alpha": float(alpha_deg), "model": aero.name, "k": aero.k,
            "eigenvalues": [[re, im] for re, im in eig_sorted],
            "modes": [{kk: v for kk, v in m.items() if kk != "participation"}
                      for m in modes if m["im"] >= 0]}
