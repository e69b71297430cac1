"""
Numerical kernel of the nonlinear CEVA model, eqs (1)-(4): valve, chambers, orifices, snubber.

Plain float arithmetic on numpy arrays so that the same source runs interpreted or compiled by
numba (``@njit``) when numba is installed; results are the same up to the last bits of libm.

State vector ``y = [x, v, p1, p2, s]``: lift x (m, 0 at the seat, positive opening), velocity v
(m/s), forward-chamber pressure p1 and return-chamber pressure p2 (Pa, gauge), servo spool
opening s (0 closed to tank .. 1 open to supply). Contact mode: 0 free, 1 held on the seat,
2 held at full lift.

Integrator: TR-BDF2 (trapezoidal stage then BDF2, L-stable, second order) with a simplified
Newton iteration on a finite-difference Jacobian, because the chamber pressures are very stiff
(an open orifice equalises a chamber in microseconds). Stops are located inside a sub-step by
cubic Hermite interpolation of (x, v) and the sub-step is redone up to the contact.
"""

import math

import numpy as np

try:  # pragma: no cover - exercised by whichever is installed
    from numba import njit
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        """Stand-in for numba.njit: return the function unchanged."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

# Indices into the parameter vector P (built by ceva_ros.core.plant.CevaPlant).
I_M, I_K, I_FP, I_XMAX, I_A1, I_A2, I_PS, I_PT = 0, 1, 2, 3, 4, 5, 6, 7
I_BETA, I_V10, I_V20, I_CLEAK, I_RHO, I_NU, I_BF = 8, 9, 10, 11, 12, 13, 14
I_CQMAX, I_LAMT, I_LAML, I_NEXP = 15, 16, 17, 18
I_ASUP, I_ATANK, I_ARET, I_TAUSP = 19, 20, 21, 22
I_SNC_LEN, I_SNC_AMIN, I_SNC_P, I_SNO_LEN, I_SNO_AMIN, I_SNO_P, I_SNUB = 23, 24, 25, 26, 27, 28, 29
I_ESEAT, I_ETOP, I_VSTICK, I_PMIN = 30, 31, 32, 33
N_PARAMS = 34

MODE_FREE, MODE_SEAT, MODE_TOP = 0, 1, 2

# While the spool is this far from its target, sub-steps are TRANSIENT_REFINE times finer.
TRANSIENT_SPOOL = 0.02
TRANSIENT_REFINE = 4

# A rebound off the seat counts as a bounce once the valve clears this height (m); the apex of
# a rebound is taken from the sub-step's cubic Hermite (a rebound can be shorter than a step).
BOUNCE_HEIGHT = 10e-6

# Newton scaling of the state components (m, m/s, Pa, Pa, 1): finite-difference steps use
# 1e-7 of max(|y|, 1e3 * _SCALE); the iteration stops when every correction is below
# 1e-8 |y| + _TOL (far below the model's own truncation error, see test_plant).
_SCALE = np.array([1e-6, 1e-3, 1e3, 1e3, 1e-6])
_TOL = np.array([1e-11, 1e-8, 0.1, 0.1, 1e-10])


@njit(cache=True)
def discharge_coefficient(lam, P):
    """
    Flow coefficient Cq(lambda) of an orifice, lambda = D_h / nu * sqrt(2 |dp| / rho).

    Turbulent (constant ``cq_max``) above ``lam_t``; transitional ``cq_max (lam/lam_t)^n`` below
    it (the empirical exponent n is calibrated to Figure 9, see docs/calibration.md); laminar
    (Cq proportional to lambda, so Q proportional to dp/nu) below ``lam_l``.
    """
    cq_max = P[I_CQMAX]
    lam_t = P[I_LAMT]
    lam_l = P[I_LAML]
    n = P[I_NEXP]
    if lam >= lam_t:
        return cq_max
    if lam >= lam_l:
        return cq_max * (lam / lam_t) ** n
    return cq_max * (lam_l / lam_t) ** n * (lam / lam_l)


@njit(cache=True)
def orifice_flow(area, dp, P):
    """Orifice equation (4): Q = Cq A0 sqrt(2 |dp| / rho), signed like dp, m^3/s."""
    if area <= 0.0 or dp == 0.0:
        return 0.0
    w = math.sqrt(2.0 * abs(dp) / P[I_RHO])
    dh = math.sqrt(4.0 * area / math.pi)
    lam = dh / P[I_NU] * w
    q = discharge_coefficient(lam, P) * area * w
    return q if dp > 0.0 else -q


@njit(cache=True)
def snubber_area(dist, length, amin, expo, aport):
    """
    Open area of a hydraulic snubber (section 2.1) at distance ``dist`` from its stop.

    Engaged within ``length`` of the stop: the area shrinks from the port area ``aport`` at
    engagement to the snubber orifice ``amin`` at the stop as (dist/length)^expo; outside it
    the snubber does not restrict (infinite area). The flow path's area is the smaller of the
    servo edge and the snubber, so the restriction starts continuously at engagement.
    """
    if dist >= length:
        return math.inf
    r = dist / length
    if r < 0.0:
        r = 0.0
    return amin + (aport - amin) * r ** expo


@njit(cache=True)
def net_force(x, v, p1, p2, P):
    """Right-hand side of eq (1) without inertia: P1 A1 - P2 A2 - k x - F_p - b_f v (N)."""
    return p1 * P[I_A1] - p2 * P[I_A2] - P[I_K] * x - P[I_FP] - P[I_BF] * v


@njit(cache=True)
def supply_flows(x, p1, p2, s, P):
    """
    Orifice flows of eq (4) at lift ``x``: supply -> chamber 1, chamber 1 -> tank, supply -> 2.

    Chamber 1 is switched by the spool ``s`` (clipped to 0..1) between the supply edge
    ``A_sup s`` and the tank edge ``A_tank (1 - s)`` (in series with the closing snubber);
    chamber 2 is fed from the supply through ``A_ret``, its outflow (negative: back into the
    supply line) passing the opening snubber near full lift. Returns ``(q_s1, q_1t, q_s2)``
    in m^3/s; ``q_s1 + q_s2`` is what the supply delivers.
    """
    xmax = P[I_XMAX]
    ps = P[I_PS]
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    a_sup = P[I_ASUP] * s
    a_tank = P[I_ATANK] * (1.0 - s)
    a_ret = P[I_ARET]
    if P[I_SNUB] > 0.5:
        a_tank = min(a_tank, snubber_area(x, P[I_SNC_LEN], P[I_SNC_AMIN], P[I_SNC_P],
                                          P[I_ATANK]))
    q_s1 = orifice_flow(a_sup, ps - p1, P)
    q_1t = orifice_flow(a_tank, p1 - P[I_PT], P)
    dp2 = ps - p2
    if dp2 < 0.0 and P[I_SNUB] > 0.5:  # outflow of chamber 2 passes the opening snubber
        a_ret = min(a_ret, snubber_area(xmax - x, P[I_SNO_LEN], P[I_SNO_AMIN], P[I_SNO_P],
                                        P[I_ARET]))
    q_s2 = orifice_flow(a_ret, dp2, P)
    return q_s1, q_1t, q_s2


@njit(cache=True)
def supplied_flow(y, P):
    """Net flow out of the supply line at state ``y`` (m^3/s): ``q_s1 + q_s2`` of eq (4)."""
    q_s1, _q_1t, q_s2 = supply_flows(y[0], y[2], y[3], y[4], P)
    return q_s1 + q_s2


@njit(cache=True)
def rhs(y, mode, s_tgt, P, out):
    """
    Time derivative of the state: eqs (1)-(4) with the servo spool and the snubbers.

    Forward chamber 1 (area A1) is switched by the servo valve between supply (edge A_sup * s)
    and tank (edge A_tank * (1 - s), in series with the closing snubber); return chamber 2
    (area A2) is fed from the supply through A_ret (eq 4, Q2), its outflow passing the opening
    snubber near full lift. Leakage C (P1 - P2) flows from chamber 1 to 2 (eqs 2, 3).
    """
    x = y[0]
    v = y[1]
    p1 = y[2]
    p2 = y[3]
    xmax = P[I_XMAX]
    a1 = P[I_A1]
    a2 = P[I_A2]
    q_s1, q_1t, q_s2 = supply_flows(x, p1, p2, y[4], P)
    q_leak = P[I_CLEAK] * (p1 - p2)
    v1 = P[I_V10] + a1 * x
    v2 = P[I_V20] + a2 * (xmax - x)
    beta = P[I_BETA]
    vel = v if mode == MODE_FREE else 0.0
    dp1dt = beta / v1 * (q_s1 - q_1t - a1 * vel - q_leak)
    dp2dt = beta / v2 * (q_s2 + a2 * vel + q_leak)
    # Cavitation floor: a chamber cannot be pulled below the vapour limit.
    if p1 <= P[I_PMIN] and dp1dt < 0.0:
        dp1dt = 0.0
    if p2 <= P[I_PMIN] and dp2dt < 0.0:
        dp2dt = 0.0
    if mode == MODE_FREE:
        out[0] = v
        out[1] = net_force(x, v, p1, p2, P) / P[I_M]
    else:
        out[0] = 0.0
        out[1] = 0.0
    out[2] = dp1dt
    out[3] = dp2dt
    out[4] = (s_tgt - y[4]) / P[I_TAUSP]


@njit(cache=True)
def _lu_factor(a, piv):
    """In-place LU factorisation with partial pivoting of the small dense matrix ``a``."""
    n = a.shape[0]
    for c in range(n):
        p = c
        best = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[r, c]) > best:
                best = abs(a[r, c])
                p = r
        piv[c] = p
        if p != c:
            for j in range(n):
                tmp = a[c, j]
                a[c, j] = a[p, j]
                a[p, j] = tmp
        d = a[c, c]
        for r in range(c + 1, n):
            a[r, c] /= d
            f = a[r, c]
            if f != 0.0:
                for j in range(c + 1, n):
                    a[r, j] -= f * a[c, j]


@njit(cache=True)
def _lu_solve(lu, piv, b):
    """Solve in place (b becomes x) with the factors of ``_lu_factor``."""
    n = b.shape[0]
    for c in range(n):
        p = piv[c]
        if p != c:
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
    for r in range(n):
        acc = b[r]
        for j in range(r):
            acc -= lu[r, j] * b[j]
        b[r] = acc
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for j in range(r + 1, n):
            acc -= lu[r, j] * b[j]
        b[r] = acc / lu[r, r]


@njit(cache=True)
def _newton_matrix(y, mode, s_tgt, P, dh, f0, lu, piv, yp, fp):
    """Factor I - dh * J, with J the finite-difference Jacobian of rhs at y, into lu/piv."""
    n = y.shape[0]
    for j in range(n):
        yp[j] = y[j]
    for j in range(n):
        step = 1e-7 * max(abs(y[j]), _SCALE[j] * 1e3)
        yp[j] = y[j] + step
        rhs(yp, mode, s_tgt, P, fp)
        yp[j] = y[j]
        for i in range(n):
            lu[i, j] = -dh * (fp[i] - f0[i]) / step
        lu[j, j] += 1.0
    _lu_factor(lu, piv)


@njit(cache=True)
def _implicit_stage(c, y, mode, s_tgt, P, dh, lu, piv, f, g):
    """
    Solve y = c + dh f(y) in place (y holds the guess) by simplified Newton.

    Returns the number of iterations used, or -1 when it did not converge.
    """
    n = y.shape[0]
    for it in range(12):
        rhs(y, mode, s_tgt, P, f)
        for i in range(n):
            g[i] = y[i] - c[i] - dh * f[i]
        _lu_solve(lu, piv, g)
        done = True
        for i in range(n):
            y[i] -= g[i]
            if abs(g[i]) > 1e-8 * abs(y[i]) + _TOL[i]:
                done = False
        if done:
            return it + 1
    return -1


@njit(cache=True)
def trbdf2_step(y, mode, s_tgt, P, h, W, lu, piv, jac):
    """
    One TR-BDF2 step of length h (second order, L-stable); returns the new state (W[5]).

    ``W`` is a (10, n) work array, ``lu``/``piv`` the factored Newton matrix I - d h J, kept
    between steps while ``jac`` = [valid, d h, mode, s_tgt] still describes it and the iteration
    converges quickly; it is refreshed when the iteration slows down, so the Jacobian is only
    recomputed in transients. Falls back to two half steps when Newton does not converge.
    """
    gamma = 2.0 - math.sqrt(2.0)
    dh = gamma / 2.0 * h  # equals (1 - gamma) / (2 - gamma) * h: one matrix for both stages
    n = y.shape[0]
    f0 = W[0]
    c = W[3]
    yg = W[4]
    y1 = W[5]
    rhs(y, mode, s_tgt, P, f0)
    fresh = False
    if not (jac[0] > 0.5 and jac[1] == dh and jac[2] == mode and jac[3] == s_tgt):
        _newton_matrix(y, mode, s_tgt, P, dh, f0, lu, piv, W[1], W[2])
        jac[0] = 1.0
        jac[1] = dh
        jac[2] = mode
        jac[3] = s_tgt
        fresh = True
    for i in range(n):
        c[i] = y[i] + dh * f0[i]
        yg[i] = y[i] + gamma * h * f0[i]
    it1 = _implicit_stage(c, yg, mode, s_tgt, P, dh, lu, piv, W[6], W[7])
    a = 1.0 / (gamma * (2.0 - gamma))
    b = (1.0 - gamma) ** 2 / (gamma * (2.0 - gamma))
    ext = (1.0 - gamma) / gamma
    for i in range(n):
        c[i] = a * yg[i] - b * y[i]
        y1[i] = yg[i] + (yg[i] - y[i]) * ext
    it2 = -1
    if it1 > 0:
        it2 = _implicit_stage(c, y1, mode, s_tgt, P, dh, lu, piv, W[6], W[7])
    if it1 < 0 or it2 < 0 or it1 > 4 or it2 > 4:
        jac[0] = 0.0  # slow or failed: refresh the Jacobian next time
        if (it1 < 0 or it2 < 0) and h > 1e-8:
            if not fresh:
                return trbdf2_step(y, mode, s_tgt, P, h, W, lu, piv, jac)
            ym = trbdf2_step(y, mode, s_tgt, P, 0.5 * h, W, lu, piv, jac).copy()
            return trbdf2_step(ym, mode, s_tgt, P, 0.5 * h, W, lu, piv, jac)
    y1[4] = min(max(y1[4], 0.0), 1.0)
    return y1


@njit(cache=True)
def _hermite_root(x0, v0, x1, v1, h, level):
    """
    Fraction theta in (0, 1] where the cubic Hermite of (x, v) over h crosses ``level``.

    A start exactly on the level (just after a rebound) counts as being on the side the
    velocity points to, so the crossing found is the return, not the start.
    """
    lo = 0.0
    hi = 1.0
    f_lo = x0 - level
    if f_lo == 0.0:
        f_lo = v0
    for _ in range(60):
        th = 0.5 * (lo + hi)
        t2 = th * th
        t3 = t2 * th
        xm = ((2 * t3 - 3 * t2 + 1) * x0 + (t3 - 2 * t2 + th) * h * v0
              + (-2 * t3 + 3 * t2) * x1 + (t3 - t2) * h * v1)
        f = xm - level
        if (f > 0.0) == (f_lo > 0.0):
            lo = th
            f_lo = f
        else:
            hi = th
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


@njit(cache=True)
def _hermite_max(x0, v0, x1, v1, h, upto):
    """Largest value of the cubic Hermite of (x, v) over [0, upto] of a step h (16 samples)."""
    best = x0
    for i in range(1, 17):
        th = upto * i / 16.0
        t2 = th * th
        t3 = t2 * th
        xm = ((2 * t3 - 3 * t2 + 1) * x0 + (t3 - 2 * t2 + th) * h * v0
              + (-2 * t3 + 3 * t2) * x1 + (t3 - t2) * h * v1)
        if xm > best:
            best = xm
    return best


@njit(cache=True)
def advance(y, mode, s_tgt, P, h_total, nsub, t0, ev):
    """
    Advance the state over ``h_total`` seconds in ``nsub`` sub-steps with stop events.

    ``ev`` (float array, length 10) accumulates events of this call: [0] time of the first seat
    impact (nan if none), [1] largest |v| of the seat impacts, [2] time of the first arrival at
    full lift, [3] number of seat bounces (rebounds that clear BOUNCE_HEIGHT), [4] time of the
    last seat lift-off, [5] |v| at the first top arrival, [6] the oil volume the supply
    delivered (m^3: ``q_s1 + q_s2`` of eq (4) by the trapezoidal rule over the sub-steps),
    [7] rebound-pending flag (carried between calls by the caller), [8] / [9] largest /
    smallest velocity at sub-step ends.
    Returns the new state vector and mode.
    """
    xmax = P[I_XMAX]
    n = y.shape[0]
    W = np.empty((10, n))
    lu = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    jac = np.zeros(4)
    y = y.copy()
    y1 = np.empty(n)
    yc = np.empty(n)
    h_nom = h_total / nsub
    t = t0
    t_end = t0 + h_total
    guard = 0
    q0 = supplied_flow(y, P)  # the supply's flow at the current state (ev[6])
    while t_end - t > 1e-13 and guard < 100000:
        guard += 1
        # transients (spool travelling) get finer sub-steps: that is where the error lives
        h = h_nom if abs(y[4] - s_tgt) < TRANSIENT_SPOOL else h_nom / TRANSIENT_REFINE
        h = min(h, t_end - t)
        y1[:] = trbdf2_step(y, mode, s_tgt, P, h, W, lu, piv, jac)
        if mode != MODE_FREE:  # held on a stop: lift and velocity are exact
            y1[0] = 0.0 if mode == MODE_SEAT else xmax
            y1[1] = 0.0
        if mode == MODE_FREE:
            hit_seat = y1[0] < 0.0
            hit_top = y1[0] > xmax
            if hit_seat or hit_top:
                level = 0.0 if hit_seat else xmax
                th = _hermite_root(y[0], y[1], y1[0], y1[1], h, level)
                if ev[7] > 0.5 and _hermite_max(y[0], y[1], y1[0], y1[1], h, th) > BOUNCE_HEIGHT:
                    ev[3] += 1.0  # the rebound cleared the bounce height before this impact
                    ev[7] = 0.0
                hc = th * h
                if hc > 1e-12:
                    yc[:] = trbdf2_step(y, mode, s_tgt, P, hc, W, lu, piv, jac)
                else:
                    yc[:] = y
                t += hc
                yc[0] = level
                q1 = supplied_flow(yc, P)
                ev[6] += 0.5 * (q0 + q1) * hc
                q0 = q1
                vimp = yc[1]
                if hit_seat:
                    if math.isnan(ev[0]):
                        ev[0] = t
                    if not abs(vimp) <= ev[1]:  # largest seat impact (nan-safe)
                        ev[1] = abs(vimp)
                    if abs(vimp) > P[I_VSTICK]:
                        yc[1] = -P[I_ESEAT] * vimp
                        ev[7] = 1.0  # rebound pending: a bounce once it clears BOUNCE_HEIGHT
                    else:
                        yc[1] = 0.0
                        ev[7] = 0.0
                        mode = MODE_SEAT
                else:
                    if math.isnan(ev[2]):
                        ev[2] = t
                        ev[5] = abs(vimp)
                    if abs(vimp) > P[I_VSTICK]:
                        yc[1] = -P[I_ETOP] * vimp
                    else:
                        yc[1] = 0.0
                        mode = MODE_TOP
                y[:] = yc
                continue
            if ev[7] > 0.5 and _hermite_max(y[0], y[1], y1[0], y1[1], h, 1.0) > BOUNCE_HEIGHT:
                ev[3] += 1.0  # a rebound that cleared the bounce height
                ev[7] = 0.0
            q1 = supplied_flow(y1, P)
            ev[6] += 0.5 * (q0 + q1) * h
            q0 = q1
            y[:] = y1
            t += h
            if y[1] > ev[8]:
                ev[8] = y[1]
            if y[1] < ev[9]:
                ev[9] = y[1]
        else:
            # held on a stop: release when the net force turns away from the stop
            f0 = net_force(y[0], 0.0, y[2], y[3], P)
            f1 = net_force(y1[0], 0.0, y1[2], y1[3], P)
            away0 = f0 > 0.0 if mode == MODE_SEAT else f0 < 0.0
            away1 = f1 > 0.0 if mode == MODE_SEAT else f1 < 0.0
            if away1 and not away0 and f1 != f0:
                # locate the release by regula falsi on the net force (a few re-integrations)
                lo, hi, flo, fhi = 0.0, 1.0, f0, f1
                th = f0 / (f0 - f1)
                for _ in range(8):
                    yc[:] = trbdf2_step(y, mode, s_tgt, P, th * h, W, lu, piv, jac)
                    fm = net_force(yc[0], 0.0, yc[2], yc[3], P)
                    if abs(fm) < 1e-6 * (abs(f0) + abs(f1)):
                        break
                    if (fm > 0.0) == (flo > 0.0):
                        lo, flo = th, fm
                    else:
                        hi, fhi = th, fm
                    th = lo + (hi - lo) * flo / (flo - fhi)
                hc = th * h
                if hc > 1e-12:
                    y[:] = trbdf2_step(y, mode, s_tgt, P, hc, W, lu, piv, jac)
                    q1 = supplied_flow(y, P)
                    ev[6] += 0.5 * (q0 + q1) * hc
                    q0 = q1
                t += hc
                if mode == MODE_SEAT:
                    ev[4] = t
                mode = MODE_FREE
                continue
            if away0:
                if mode == MODE_SEAT:
                    ev[4] = t
                mode = MODE_FREE
                continue
            q1 = supplied_flow(y1, P)
            ev[6] += 0.5 * (q0 + q1) * h
            q0 = q1
            y[:] = y1
            t += h
    return y, mode
