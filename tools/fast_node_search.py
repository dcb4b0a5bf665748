"""Vectorised random search of one design node of delta65 (companion of calibrate_delta65.py).

Evaluates eq. (13)/(14) eigenvalues for many candidate parameter sets at once (batched
``np.linalg.eigvals``) and prints the feasible candidates closest to the current tables.

    python tools/fast_node_search.py --alpha 40 --samples 200000
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from highalpha_env.aircraft import G0, Aircraft  # noqa: E402

COLS = ("Cl_beta_att", "Cl_beta_d", "Cn_beta_att", "Cn_beta_d", "Cl_p_att", "Cl_r_att",
        "Cn_p_att", "Cn_r_att", "tau_l", "tau_n", "Cy_beta")


def matrices(ac: Aircraft, alpha: float, P: dict, k=None):
    """Batched A of the unsteady (k None) or derivative model at reduced frequency k."""
    fc = ac.trim(alpha)
    a, V, q = fc.alpha, fc.V, fc.qbar
    S, b, m = ac.area_m2, ac.span_m, ac.mass_kg
    ky, kl, kn = q * S / (m * V), q * S * b / ac.Ix_kgm2, q * S * b / ac.Iz_kgm2
    hat = b / (2 * V)
    N = len(P["tau_l"])
    sa, ca = math.sin(a), math.cos(a)
    d = {c: {"beta": P[f"{c}_beta_att"].copy(), "p": P[f"{c}_p_att"].copy(), "r": P[f"{c}_r_att"].copy()}
         for c in ("Cl", "Cn")}
    n = 6 if k is None else 4
    A = np.zeros((N, n, n))
    if k is not None:
        for c, tau in (("Cl", P["tau_l"]), ("Cn", P["tau_n"])):
            f = 1 / (1 + (tau * k) ** 2)
            bd = P[f"{c}_beta_d"]
            d[c]["beta"] += bd * f
            d[c]["p"] -= tau * bd * sa * f
            d[c]["r"] += tau * bd * ca * f
    A[:, 0, 0] = ky * P["Cy_beta"]
    A[:, 0, 1] = sa
    A[:, 0, 2] = -ca
    A[:, 0, 3] = G0 / V * ca
    for row, c, g in ((1, "Cl", kl), (2, "Cn", kn)):
        A[:, row, 0] = g * d[c]["beta"]
        A[:, row, 1] = g * hat * d[c]["p"]
        A[:, row, 2] = g * hat * d[c]["r"]
    A[:, 3, 1] = 1.0
    A[:, 3, 2] = math.tan(a)
    if k is None:
        A[:, 1, 4] = kl
        A[:, 2, 5] = kn
        A[:, 4, 0] = P["Cl_beta_d"] / (P["tau_l"] * hat)
        A[:, 4, 4] = -1 / (P["tau_l"] * hat)
        A[:, 5, 0] = P["Cn_beta_d"] / (P["tau_n"] * hat)
        A[:, 5, 5] = -1 / (P["tau_n"] * hat)
    return A


def k_effect(e1, e3):
    from scipy.optimize import linear_sum_assignment
    out = np.empty(len(e1))
    for i in range(len(e1)):
        C = np.abs(e1[i][:, None] - e3[i][None, :])
        r, c = linear_sum_assignment(C)
        out[i] = C[r, c].mean()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--alpha", type=float, default=40.0)
    ap.add_argument("--samples", type=int, default=100000)
    ap.add_argument("--keff-min", type=float, default=3.4, help="k effect must exceed this (C5)")
    ap.add_argument("--lam", type=float, nargs=2, default=(0.6, 1.5), help="unsteady divergence range")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tv-ratio", type=float, default=0.0, help="min TV/aileron projection on the divergence")
    ap.add_argument("--c4", type=float, nargs="*", help="lag eigenvalue targets, 1/s")
    ap.add_argument("--keff-max", type=float, default=np.inf, help="k effect must stay below this (C5)")
    ap.add_argument("--box", nargs="*", default=[], help="override box entries: NAME=LO,HI")
    ap.add_argument("--one-unstable", action="store_true", help="all other eigenvalues Re < -stable_margin")
    ap.add_argument("--stable-margin", type=float, default=0.05)
    ap.add_argument("--by-lam", action="store_true", help="list the strongest divergences first")
    a = ap.parse_args()
    ac = Aircraft.load()
    base = {c: ac.table(c, a.alpha) for c in COLS}
    box = {"Cl_beta_att": (-0.21, -0.17), "Cl_beta_d": (0.2, 0.6), "Cn_beta_att": (-0.02, 0.01),
           "Cn_beta_d": (-0.03, 0.04), "Cl_p_att": (-0.6, -0.2), "Cl_r_att": (0.0, 0.6),
           "Cn_p_att": (-0.15, 0.0), "Cn_r_att": (-0.2, -0.02), "tau_l": (8.0, 70.0), "tau_n": (8.0, 70.0),
           "Cy_beta": (-0.55, -0.35)}
    for item in a.box:
        name, rng_ = item.split("=")
        box[name] = tuple(map(float, rng_.split(",")))
    rng = np.random.default_rng(a.seed)
    P = {c: rng.uniform(*box[c], a.samples) for c in COLS}
    eu = np.linalg.eigvals(matrices(ac, a.alpha, P))
    ed = {k: np.linalg.eigvals(matrices(ac, a.alpha, P, k)) for k in (0.026, 0.046, 0.07)}
    ru = eu.real.max(1)
    ok = (ru > a.lam[0]) & (ru < a.lam[1])
    print("divergence range:", ok.sum(), file=sys.stderr)
    if a.one_unstable:
        # paper §IV.B.2: "the unstable system with one positive real value"; every other mode
        # decays at least as fast as 1/(20 s), so a regulator that only mirrors the divergence
        # (the minimum-energy LQR) recovers within the env's 30 s
        second = np.sort(eu.real, 1)[:, -2]
        ok &= second < -a.stable_margin
        print("+ one unstable:", ok.sum(), file=sys.stderr)
    # C1: an oscillatory pair with 1.5 <= Im and |λ| <= 2.5, stable
    osc = np.where(eu.imag > 0.05, eu, np.nan)
    im = np.nanmax(osc.imag, 1)
    j = np.nanargmax(np.nan_to_num(osc.imag, nan=-1), 1)
    dr = eu[np.arange(len(eu)), j]
    ok &= (im >= 1.6) & (np.abs(dr) <= 2.45) & (dr.real < -0.05)
    print("+ C1:", ok.sum(), file=sys.stderr)
    for k, e in ed.items():
        rd = e.real.max(1)
        ok &= (rd > 0.005) & (ru > rd + 0.02) & (np.abs(e.imag).max(1) < 0.45)
        print(f"+ C2, C3 at k={k}:", ok.sum(), file=sys.stderr)
    if a.c4:
        # C4: distinct real eigenvalues within 25 % of each target (labels are checked by the tests)
        real = np.where(np.abs(eu.imag) < 0.05, eu.real, np.nan)
        used = np.zeros(real.shape, bool)
        for tgt in a.c4:
            close = np.abs(real / tgt - 1) <= 0.25
            close &= ~used
            has = close.any(1)
            first = np.argmax(close, 1)
            used[np.arange(len(used)), first] |= has
            ok &= has
        print("+ C4:", ok.sum(), file=sys.stderr)
    # physical: static C_lβ unstable beyond 33°, |C_nβ,st| small vs |C_lβ,st|
    st = P["Cl_beta_att"] + P["Cl_beta_d"]
    ok &= (st > 0.01) & (np.abs(P["Cn_beta_att"] + P["Cn_beta_d"]) <= 0.2 * np.abs(st) + 0.005)
    # Fig. 10a: thrust vectoring must act on the divergence ≥ tv_ratio × more than the aileron:
    # projections of the two input columns on the left eigenvector of the largest eigenvalue
    if a.tv_ratio > 0:
        lam_l, W = np.linalg.eig(np.transpose(matrices(ac, a.alpha, P), (0, 2, 1)))
        jmax = np.argmax(lam_l.real, 1)
        w = np.real(W[np.arange(len(W)), :, jmax])  # (N, 6), real for a real eigenvalue
        fc = ac.trim(a.alpha)
        kl = fc.qbar * ac.area_m2 * ac.span_m / ac.Ix_kgm2
        kn = fc.qbar * ac.area_m2 * ac.span_m / ac.Iz_kgm2
        bt = np.array([-ac.thrust_N / (ac.mass_kg * fc.V), 0, ac.thrust_N * ac.thrust_arm_m / ac.Iz_kgm2, 0, 0, 0])
        ba = np.array([0, kl * ac.table("Cl_da", a.alpha), kn * ac.table("Cn_da", a.alpha), 0, 0, 0])
        ratio = np.abs(w @ bt) / np.maximum(np.abs(w @ ba), 1e-12)
        ok &= ratio >= a.tv_ratio
        print(f"+ TV/aileron projection >= {a.tv_ratio}:", ok.sum(), file=sys.stderr)
    idx = np.flatnonzero(ok)
    print(f"{len(idx)} of {a.samples} satisfy C1–C3 and the divergence range", file=sys.stderr)
    if not len(idx):
        return
    ke = k_effect(ed[0.026][idx], ed[0.07][idx])
    good = idx[(ke > a.keff_min) & (ke < a.keff_max)]
    print(f"{len(good)} also have k effect > {a.keff_min}", file=sys.stderr)
    scale = {c: box[c][1] - box[c][0] for c in COLS}
    dist = sum(((P[c][good] - base[c]) / scale[c]) ** 2 for c in COLS)
    order = np.argsort(-ru[good]) if a.by_lam else np.argsort(dist)
    for i in good[order][:5]:
        print({c: round(float(P[c][i]), 4) for c in COLS}, "lam_u", round(float(ru[i]), 3),
              "keff", round(float(ke[list(idx).index(i)]), 2))


if __name__ == "__main__":
    main()
