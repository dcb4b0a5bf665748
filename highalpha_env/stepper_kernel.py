"""The nonlinear model's control period as one compiled loop over rows (Numba), for :class:`~highalpha_env.dynamics.Stepper`.

Why: the NumPy step (:meth:`Stepper._rk4 <highalpha_env.dynamics.Stepper>`) evaluates eq. (15)
four times per period on whole columns; at the vector env's batch sizes (N ~ 10³) its cost is
the count of NumPy calls (~55 per stage at a fixed cost each), not the arithmetic. Here the same
period — classical RK4 along the input ramp, each row sub-stepped by its own ``m = ⌈|λ| dt /
LAMBDA_DT⌉`` from the lag rows' eigenvalue bound at the period's start — runs in machine code,
each stage as a few loops over the rows (structure of arrays, on buffers of a few kB) that the
compiler turns into SIMD instructions; the rows of each sub-step count are then integrated as
one smaller batch, as the NumPy path does.

The formulas are those of :func:`highalpha_env.nonlinear_rhs.lag_rate_hat` (eq. 6 with Fig. 3's
saturating static part, Fig. 7's τ(|β|) and C_att(|β|), the band terms and the constructed fold
of :func:`~highalpha_env.aero.hysteresis_schedule`), of
:meth:`~highalpha_env.aero.NonlinearLagSet.stiffness_bound` (the sub-step rule) and of the
Stepper's rigid-body rows (eq. 14's linear rows, C_att's correction through G, the large-bank
kinematics (g/V) cos α0 sin φ and r cos φ tan α0 with sin φ, cos φ from one sine of φ/2 as the
Stepper does). They are evaluated in the NumPy path's order where it matters for rounding (the
static part, ΔC and the eigenvalue bound, so that the sub-step counts agree), so the results
equal the NumPy Stepper's to rounding (``tests/test_nonlinear_step_reference.py`` holds both
to 1e-12 of a textbook RK4 on :func:`~highalpha_env.nonlinear_rhs.rhs_numpy`).

Errors are not raised here: a row on which the NumPy path could raise or behave differently —
a stage's |β| beyond the tables (or NaN), an eigenvalue bound past ``MAX_SUBSTEPS`` sub-steps
(or NaN) — is *flagged*, and the caller then runs the NumPy path on the whole batch, which
raises :class:`~highalpha_env.dynamics.SideslipRangeError` or
:class:`~highalpha_env.dynamics.StiffnessError` with its usual message (or returns its numbers).
A flag costs one NumPy period; a flight that stays in the tables never sees one.

A row's result does not depend on the rest of its batch, bit for bit (the SIMD lanes do each
row's own operations; ``tests/test_nonlinear_step_reference.py``); the NumPy path's depends on
it at the level of rounding (its matrix products, the batch-wide choice of the sin φ formula).

Numba is optional: :data:`AVAILABLE` is False without it and the Stepper keeps the NumPy path.
The kernel is compiled when this module is first imported (by the first nonlinear Stepper), once
per machine and source version (``cache=True``: into ``__pycache__``, or Numba's user cache
where the package is read-only); later imports load it from the cache.
"""

from __future__ import annotations

import logging
import math
import threading

import numpy as np

try:  # optional: the NumPy path is complete without it
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

#: Whether the compiled kernel can be used (Numba importable).
AVAILABLE = numba is not None

# The kernel is compiled when this module is imported (the first nonlinear Stepper): seconds on a
# new machine or after an edit, a fraction of a second from the cache. Say so if it takes long.
_NOTICE = threading.Timer(3.0, lambda: logging.getLogger(__name__).warning(
    "compiling the nonlinear step's kernel (Numba; once per machine and source version, then cached)"))
_NOTICE.daemon = True
if AVAILABLE:
    _NOTICE.start()

# columns of the per-lag parameter table (pack_lags)
(_BD_SAT, _BETA_D, _CUBIC, _SAT, _HAS_SAT, _TAU1, _DTAU, _PSI1, _PSI2, _K0, _K2, _K3,
 _B1R, _B2R, _INV_RAMP, _BAND1, _BAND2, _K0B, _K2B, _K3B, _HAS_BAND,
 _HB0, _HB1, _HB2, _HBF, _HB3, _K0H, _K2H, _K3H, _HSTR, _HAS_HYST, _ATT_GAIN, _HAS_ATT,
 _S0, _S1, _S2, _NCOL) = range(37)


def pack_lags(lag_set) -> np.ndarray | None:
    """The kernel's table of a :class:`~highalpha_env.aero.NonlinearLagSet`: (L, 36) floats, one row
    per lag (the constants of eq. 6 and of its eigenvalue bound), or None where the kernel does not
    apply (a band whose start lies past its end: the NumPy path's product form of w is then used)."""
    lags = lag_set.lags
    if any(g._has_band and g.band1 > g.band2 for g in lags):
        return None
    c0, c1, c2 = (np.asarray(c, float)[:, 0] for c in lag_set._stiffness_coeffs)
    P = np.zeros((len(lags), _NCOL))
    for j, g in enumerate(lags):
        p = P[j]
        p[_BD_SAT], p[_BETA_D], p[_CUBIC] = g._bd_sat if g._has_sat else 0.0, g.beta_d, g.cubic
        p[_SAT], p[_HAS_SAT] = (g.sat, 1.0) if g._has_sat else (1.0, 0.0)
        p[_TAU1], p[_DTAU], p[_PSI1], p[_PSI2] = g.tau1, g._dtau if g._fig7_tau else 0.0, g.psi1, g.psi2
        p[_K0], p[_K2], p[_K3] = g.k0, g.k2, g.k3
        p[_B1R], p[_B2R], p[_INV_RAMP] = g.band1 - g.ramp, g.band2 + g.ramp, 1.0 / g.ramp
        p[_BAND1], p[_BAND2] = g.band1, g.band2
        p[_K0B], p[_K2B], p[_K3B], p[_HAS_BAND] = g.k0_band, g.k2_band, g.k3_band, float(g._has_band)
        if g._has_hyst:
            (b0, b1, b2, bf, b3), k0h, k2h, k3h = g._hyst
            p[_HB0:_HB3 + 1] = b0, b1, b2, bf, b3
            p[_K0H], p[_K2H], p[_K3H], p[_HSTR], p[_HAS_HYST] = k0h, k2h, k3h, g.hyst_strength, 1.0
        if g._fig7_att and g.att_beta != 0.0:
            p[_ATT_GAIN], p[_HAS_ATT] = g._att_gain, 1.0
        p[_S0], p[_S1], p[_S2] = c0[j], c1[j], c2[j]
    return P


def _jit(f=None, signature=None):
    """``numba.njit`` with the options of this module (the identity without Numba): cached on disk,
    NumPy's division semantics (no zero-division checks in the loops)."""
    if f is None:
        return lambda g: _jit(g, signature)
    if not AVAILABLE:
        return f
    opts = dict(cache=True, error_model="numpy", nogil=True)
    return numba.njit(signature, **opts)(f) if signature else numba.njit(**opts)(f)


# One explicit signature for the entry point: z and out in any memory order (the Stepper's are
# column-major, a single row is both; each layout would otherwise be compiled on its own).
_ADVANCE_SIGNATURE = ("UniTuple(int64, 2)(float64[:, :], float64[:, :], float64[:, ::1], float64[:, ::1], "
                      "float64[:, ::1], float64, float64, float64, float64, float64, float64, int64)")


@_jit
def _stage(S, U, K, T, D, W, P, G, hat, kin2g, kin_tan, beta_max):
    """ẋ at the states ``S`` (n, N) with inputs ``U`` (2, N) into ``K`` (n, N); ΔC per lag into ``D``
    (L, N); ``T`` (8, N) scratch. Returns the number of rows whose |β| is within ``beta_max``.

    Every loop runs over the rows with no call and no row-dependent branch, so that the compiler
    turns it into SIMD instructions; only tanh and sin are scalar calls, in loops of their own.
    ``W`` (n + 2, 4): the rigid rows' linear part in [x | u] (without A's (g/V) cos α0 φ and
    tan α0 r, which the kinematics replace); ``kin2g`` = 2 (g/V) cos α0.
    """
    n, N = S.shape
    L = P.shape[0]
    beta = S[0]
    A, SG, PH, TH, GG, DD, RR, Q = T[0], T[1], T[2], T[3], T[4], T[5], T[6], T[7]
    inside = 0
    for r in range(N):
        b = beta[r]
        a = abs(b)
        A[r] = a
        SG[r] = 1.0 if b > 0.0 else (-1.0 if b < 0.0 else 0.0)
        inside += a <= beta_max  # (False for a NaN)
        ph = b * b  # the static vortex part's argument (β² c₃ + 1) β, in the NumPy path's order
        ph *= P[0, _CUBIC]
        ph += 1.0
        PH[r] = ph * b
    # the rigid rows' linear part
    for i in range(4):
        Ki = K[i]
        w = W[0, i]
        for r in range(N):
            Ki[r] = S[0, r] * w
        for j in range(1, n):
            w = W[j, i]
            if w != 0.0:
                Sj = S[j]
                for r in range(N):
                    Ki[r] += Sj[r] * w
        for c in range(2):
            w = W[n + c, i]
            if w != 0.0:
                Uc = U[c]
                for r in range(N):
                    Ki[r] += Uc[r] * w
    for j in range(L):
        if j == 0 or P[j, _CUBIC] != P[0, _CUBIC] or P[j, _SAT] != P[0, _SAT] or P[j, _HAS_SAT] != P[0, _HAS_SAT]:
            if j > 0:  # another static shape: its own argument
                for r in range(N):
                    b = beta[r]
                    ph = b * b
                    ph *= P[j, _CUBIC]
                    ph += 1.0
                    PH[r] = ph * b
            if P[j, _HAS_SAT] != 0.0:
                sat = P[j, _SAT]
                for r in range(N):
                    TH[r] = math.tanh(PH[r] / sat)
            else:
                for r in range(N):
                    TH[r] = PH[r]
        scale = P[j, _BD_SAT] if P[j, _HAS_SAT] != 0.0 else P[j, _BETA_D]
        psi1, inv_d, dtau, tau1 = P[j, _PSI1], 1.0 / (P[j, _PSI2] - P[j, _PSI1]), P[j, _DTAU], P[j, _TAU1]
        k0, k2, k3 = P[j, _K0], P[j, _K2], P[j, _K3]
        Cd, Dj = S[4 + j], D[j]
        for r in range(N):
            d = TH[r] * scale
            d -= Cd[r]
            Dj[r] = d
            DD[r] = d
            g = 1.0
            if dtau != 0.0:  # τ₁/τ(|β|) of Fig. 7: smoothstep(|β|, ψ₁, ψ₂) as the NumPy path's Horner chain
                sv = (A[r] - psi1) * inv_d
                sv = min(max(sv, 0.0), 1.0)
                y = (sv * 6.0 - 15.0) * sv + 10.0
                y *= sv * sv
                y *= sv
                g = 1.0 / (y * dtau + 1.0)
            GG[r] = g
            rr = d * g
            rr /= tau1
            rr += k0
            rr += k2 * d * d
            rr += k3 * d * d * d
            RR[r] = rr
        if P[j, _HAS_BAND] != 0.0:  # w(|β|) τ₁/τ (sign β k0_b c + sign β k2_b ΔC² + k3_b ΔC³)
            b1r, b2r, inv_ramp = P[j, _B1R], P[j, _B2R], P[j, _INV_RAMP]
            k0b, k2b, k3b = P[j, _K0B], P[j, _K2B], P[j, _K3B]
            band1, band2 = P[j, _BAND1], P[j, _BAND2]
            for r in range(N):
                a, d = A[r], DD[r]
                wd = min(b2r - a, a - b1r) * inv_ramp
                wd = min(max(wd, 0.0), 1.0)
                y = (wd * 6.0 - 15.0) * wd + 10.0
                y *= wd * wd
                y *= wd
                Wt = y * GG[r]
                t = Wt * k3b
                t *= d
                t += k2b * (SG[r] * Wt)
                t *= d
                t *= d
                if k0b != 0.0:
                    cv = min(max((a - band1) / (band2 - band1), 0.0), 1.0)
                    cv = 1.0 - 2.0 * (cv * cv * cv * (10.0 + cv * (6.0 * cv - 15.0)))
                    t += k0b * (cv * (SG[r] * Wt))
                RR[r] += t
        if P[j, _HAS_HYST] != 0.0:  # the constructed fold (hysteresis_schedule), as NonlinearLagSet._fold_into
            hb0, hb1, hb2, hbf, hb3 = P[j, _HB0], P[j, _HB1], P[j, _HB2], P[j, _HBF], P[j, _HB3]
            k0h, k2h, k3h, hstr = P[j, _K0H], P[j, _K2H], P[j, _K3H], P[j, _HSTR]
            w0, w1, w2 = hb3 - hbf, hb1 - hb0, hb2 - hb1
            for r in range(N):
                a, d, sg = A[r], DD[r], SG[r]
                h0 = min(max((a - hbf) / w0, 0.0), 1.0)
                h1 = min(max((a - hb0) / w1, 0.0), 1.0)
                h2 = min(max((a - hb1) / w2, 0.0), 1.0)
                c0 = h0 * h0 * h0 * ((h0 * 6.0 - 15.0) * h0 + 10.0)
                c1 = h1 * h1 * h1 * ((h1 * 6.0 - 15.0) * h1 + 10.0)
                c2 = h2 * h2 * h2 * ((h2 * 6.0 - 15.0) * h2 + 10.0)
                fall = (1.0 - c0) * hstr
                fall *= GG[r]
                sig = c1 * fall
                kap = c2 * fall
                kap *= k0h
                u = d * k3h + k2h * (1.0 if beta[r] >= 0.0 else -1.0)  # copysign(k2h, β) (sig = 0 at β = 0)
                u *= sig
                u *= d
                u *= d
                RR[r] += u
                RR[r] += kap * sg
        Kj = K[4 + j]
        for r in range(N):
            Kj[r] = RR[r] / hat
        if P[j, _HAS_ATT] != 0.0:  # C_att's Fig. 7 correction sign β ∫ smoothstep(|β|, ψ₁, ψ₂) through G
            psi2, gain = P[j, _PSI2], P[j, _ATT_GAIN]
            dpsi = psi2 - psi1
            for r in range(N):
                a = A[r]
                sv = (a - psi1) * inv_d
                sv = min(max(sv, 0.0), 1.0)
                y = (sv - 3.0) * sv + 2.5
                s2 = sv * sv
                y *= s2
                y *= s2
                q = y * dpsi + max(a - psi2, 0.0)
                Q[r] = q * SG[r] * gain
            for i in range(4):
                gi = G[j, i]
                if gi != 0.0:
                    Ki = K[i]
                    for r in range(N):
                        Ki[r] += Q[r] * gi
    # the large-bank kinematics: sin φ and cos φ from one sine of φ/2 (as the NumPy Stepper), where
    # |φ| ≤ π (cos(φ/2) ≥ 0); beyond, directly
    phi, p_r = S[3], S[2]
    far = 0
    for r in range(N):
        TH[r] = math.sin(phi[r] * 0.5)
        far += abs(phi[r] * 0.5) > 0.5 * math.pi
    K0, K3 = K[0], K[3]
    for r in range(N):
        sh = TH[r]
        c2 = 1.0 - sh * sh
        K0[r] += kin2g * (math.sqrt(c2) * sh)
        K3[r] += kin_tan * ((c2 - sh * sh) * p_r[r])
    if far:
        for r in range(N):
            if abs(phi[r] * 0.5) > 0.5 * math.pi:
                sh = TH[r]
                c2 = 1.0 - sh * sh
                K0[r] += kin2g * (math.sin(phi[r]) * 0.5 - math.sqrt(c2) * sh)
                K3[r] += kin_tan * ((math.cos(phi[r]) - (c2 - sh * sh)) * p_r[r])
    return inside


@_jit
def _rk4(X, U0, U1, h, OUT, S, UM, K, T, D, Dtmp, W, P, G, hat, kin2g, kin_tan, beta_max):
    """One classical RK4 step of ``h`` s from ``X`` (n, N), inputs ramping ``U0`` → ``U1`` (2, N), into
    ``OUT`` (n, N); ΔC of the first stage into ``D`` (L, N). Returns the rows × stages whose |β|
    was within ``beta_max`` (4 N: all). (One call site of :func:`_stage`, so that it is compiled
    once, not inlined four times.)"""
    n, N = X.shape
    inside = 0
    for i in range(4):
        if i == 0:  # stage 1 at x, u0
            for j in range(n):
                for r in range(N):
                    S[j, r] = X[j, r]
            for c in range(2):
                for r in range(N):
                    UM[c, r] = U0[c, r]
        else:  # stages 2 and 3 at x + (h/2) k, the ramp's middle; stage 4 at x + h k3, its end
            off = h if i == 3 else 0.5 * h
            Kp = K[i - 1]
            for j in range(n):
                for r in range(N):
                    S[j, r] = X[j, r] + Kp[j, r] * off
            if i == 1:
                for c in range(2):
                    for r in range(N):
                        UM[c, r] = (U0[c, r] + U1[c, r]) * 0.5
            elif i == 3:
                for c in range(2):
                    for r in range(N):
                        UM[c, r] = U1[c, r]
        inside += _stage(S, UM, K[i], T, D if i == 0 else Dtmp, W, P, G, hat, kin2g, kin_tan, beta_max)
    sixth = h / 6.0
    for j in range(n):
        for r in range(N):
            OUT[j, r] = X[j, r] + ((K[1, j, r] + K[2, j, r]) * 2.0 + K[0, j, r] + K[3, j, r]) * sixth
    return inside


@_jit(signature=_ADVANCE_SIGNATURE)
def advance(z, out, W, P, G, hat, kin2g, kin_tan, beta_max, dt, lam_dt, max_sub):
    """One control period of every row: ``out[:, :n] = x1``, ``out[:, n:] = u1`` from ``z = [x | u0 | u1]``.

    Parameters
    ----------
    z : (N, n + 4) array
        States (rad, rad/s, -) and the input ramp's start and end deflections, rad.
    out : (N, n + 2) array
        Receives ``[x1 | u1]``.
    W : (n + 2, 4) array
        The rigid-body rows' linear part (see :func:`_stage`).
    P : (L, 36) array
        :func:`pack_lags`.
    G : (L, 4) array
        One unit of each lag's coefficient into (β̇, ṗ, ṙ, φ̇).
    hat, kin2g, kin_tan, beta_max, dt, lam_dt : float
        b/2V (s), 2 (g/V) cos α0 (1/s), tan α0, the tables' |β| limit (rad), the period (s) and
        the largest |λ| h of one RK4 step (``Stepper.LAMBDA_DT``).
    max_sub : int
        ``Stepper.MAX_SUBSTEPS``.

    Returns
    -------
    flagged, m_max : int, int
        Rows on which the NumPy path must decide (see the module docstring; 0: none) and the
        largest sub-step count used (1: none).
    """
    N = z.shape[0]
    n = out.shape[1] - 2
    L = P.shape[0]
    X, X1 = np.empty((n, N)), np.empty((n, N))
    U0, U1, UM = np.empty((2, N)), np.empty((2, N)), np.empty((2, N))
    S, K, T = np.empty((n, N)), np.empty((4, n, N)), np.empty((8, N))
    D, Dtmp = np.empty((L, N)), np.empty((L, N))
    for j in range(n):
        for r in range(N):
            X[j, r] = z[r, j]
    for c in range(2):
        for r in range(N):
            U0[c, r] = z[r, n + c]
            U1[c, r] = z[r, n + 2 + c]
    inside = _rk4(X, U0, U1, dt, X1, S, UM, K, T, D, Dtmp, W, P, G, hat, kin2g, kin_tan, beta_max)
    flagged = 4 * N - inside
    # each row's sub-steps from its lag rows' eigenvalue bound at the period's start
    # (NonlinearLagSet.stiffness_bound's order, so that the counts equal the NumPy path's)
    m_row = np.ones(N, np.int64)
    m_max = 1
    lam_max = lam_dt * max_sub
    for r in range(N):
        lam = 0.0
        for j in range(L):
            ad = abs(D[j, r])
            lj = (ad * P[j, _S2] + P[j, _S1]) * ad + P[j, _S0]
            lj /= hat
            if not lj <= lam:  # (a NaN is kept: it fails the tests below)
                lam = lj
        if not lam * dt <= lam_max:
            flagged += 1
        elif lam * dt > lam_dt:
            m = int(math.ceil(lam * (dt / lam_dt)))
            m_row[r] = m
            if m > m_max:
                m_max = m
    if m_max > 1 and flagged == 0:
        for m in range(2, m_max + 1):  # the rows of each count as one batch
            rows = np.flatnonzero(m_row == m)
            Nm = len(rows)
            if Nm == 0:
                continue
            Xs, Xn = np.empty((n, Nm)), np.empty((n, Nm))
            A0, A1, Ua, Ub, Um = np.empty((2, Nm)), np.empty((2, Nm)), np.empty((2, Nm)), np.empty((2, Nm)), np.empty((2, Nm))
            Sm, Km, Tm = np.empty((n, Nm)), np.empty((4, n, Nm)), np.empty((8, Nm))
            Dm, Dm2 = np.empty((L, Nm)), np.empty((L, Nm))
            for k in range(Nm):
                for j in range(n):
                    Xs[j, k] = X[j, rows[k]]
                for c in range(2):
                    A0[c, k], A1[c, k] = U0[c, rows[k]], U1[c, rows[k]]
            h = dt / m
            for s in range(m):  # the input ramp u0 → u1, sub-step s over [s/m, (s + 1)/m]
                fa, fb = s / m, (s + 1) / m
                for c in range(2):
                    for k in range(Nm):
                        Ua[c, k] = A0[c, k] + (A1[c, k] - A0[c, k]) * fa
                        Ub[c, k] = A0[c, k] + (A1[c, k] - A0[c, k]) * fb
                flagged += 4 * Nm - _rk4(Xs, Ua, Ub, h, Xn, Sm, Um, Km, Tm, Dm, Dm2, W, P, G, hat, kin2g, kin_tan,
                                         beta_max)
                Xs, Xn = Xn, Xs
            for k in range(Nm):
                for j in range(n):
                    X1[j, rows[k]] = Xs[j, k]
    for j in range(n):
        for r in range(N):
            out[r, j] = X1[j, r]
    for c in range(2):
        for r in range(N):
            out[r, n + c] = U1[c, r]
    return flagged, m_max


_NOTICE.cancel()
