"""The fused flight kernel: the cascade (eqs. 25-34) then one RK4 step of eqs. 18-20 per
substep, for blocks of ``LANES`` drones at once (SIMD).

`cascade.simulate` is its public face (argument checks, threads); `cascade.rotor_commands`
and `dynamics.rk4_step` are the readable numpy versions it is tested against
(tests/flight/test_control.py).

Why the layout: LLVM vectorises a loop over drones only when it can prove that the
loop's stores do not overlap its loads. Every quantity of a block therefore lives in
*one* flat scratch array ``X``, a row of ``LANES`` values per quantity (the ``R_*``
row offsets below), and each step of the model is a short loop over the lanes:
with a single base pointer and constant row offsets the dependence analysis is exact,
and the loops compile to AVX instructions (4-8x fewer arithmetic instructions than
one drone at a time). Transcendentals without a vector version here (atan2, and the
exact sin/cos of the rare large angle step) run in their own scalar lane loops.

The Euler angles' sines and cosines are computed exactly once per call and then
shifted by each step's small increment (angle addition with the increment's Taylor
series, truncation < 1e-18), so round-off cannot build up over more than one call's
substeps.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from climb_env.flight.dynamics import (
    COS_THETA_FLOOR, KERNEL_FASTMATH, P_ARM, P_G, P_INV_IXX, P_INV_IYY, P_INV_IZZ, P_INV_MASS, P_INV_TAU,
    P_IR, P_IXX, P_IYY, P_IZZ, P_KD, P_KL, P_MASS, P_TAU, P_WMAX, STATE_DIM,
)

#: Drones advanced together: two AVX registers of float64 per quantity.
LANES = 4
LEVEL_POSITION, LEVEL_VELOCITY, LEVEL_ATTITUDE, LEVEL_ROTOR = 0, 1, 2, 3
#: Indices of the packed gain vector (``control.CascadeGains.pack()``).
(G_XY_K1, G_XY_K2, G_Z_K1, G_Z_K2, G_KI, G_INT_LIM, G_VEL_K, G_ATT_K1, G_ATT_K2,
 G_YAW_K1, G_YAW_K2, G_MAX_TILT, G_MIN_THRUST, G_MODEL) = range(14)
N_GAINS = 14
#: Floor on cos(theta) cos(phi) in eq. 34, so u1 stays finite at any measured tilt.
TILT_COS_FLOOR = 0.1
#: Squared rotor speeds below this fraction of w_max^2 are round-off of a saturated rotor: 0.
MIX_ZERO = 1e-12
#: Above this angle step (rad) a stage's sine and cosine are computed directly, not shifted.
SHIFT_LIMIT = 0.1

# Rows of the scratch array: the state, the RK4 slopes and stage point, the sines and cosines
# (phi, theta, psi) of the state and of the stage point, the angles before the step, the rotor
# commands, the position-error integral, the command, the attitude references and the
# outer loop's acceleration.
R_S, R_K1, R_K2, R_K3, R_K4, R_Y = 0, 16, 32, 48, 64, 80
R_TRIG, R_TRIG2, R_ANGLE0 = 96, 102, 108
R_W, R_INT, R_CMD = 111, 115, 118
R_U1, R_PHI_REF, R_TH_REF, R_PSI_REF = 125, 126, 127, 128
R_AX, R_AY, R_AZ = 129, 130, 131
N_ROWS = 132

_FAST = {"fastmath": KERNEL_FASTMATH, "error_model": "numpy", "cache": True}


@numba.njit(inline="always", **_FAST)
def _at(row: int, lane: int) -> int:
    return row * LANES + lane


@numba.njit(inline="always", **_FAST)
def _pick(flag, a, b):  # noqa: ANN001, ANN202
    # Arithmetic select: the branch of `a if flag else b` defeats LLVM's loop vectoriser here.
    return a * flag + b * (1 - flag)


# ------------------------------------------------------------------ the model, eqs. 18-20
@numba.njit(inline="always", **_FAST)
def _derivative(X, src, trig, dst, P) -> None:  # noqa: ANN001
    """Rows dst = f(rows src) (``dynamics.state_derivative``), given the sines and cosines at trig."""
    # Parameters in locals: a load from P inside the loop might alias a store to X for all
    # LLVM knows, and would keep the loop from vectorising.
    lag, kl, arm, kd, g = P[P_TAU], P[P_KL], P[P_ARM], P[P_KD], P[P_G]
    ixx, iyy, izz, ir = P[P_IXX], P[P_IYY], P[P_IZZ], P[P_IR]
    inv_mass, inv_ixx, inv_iyy, inv_izz, inv_tau = P[P_INV_MASS], P[P_INV_IXX], P[P_INV_IYY], P[P_INV_IZZ], P[P_INV_TAU]
    for l in range(LANES):
        # The rotors' state, or the command itself without lag: both loaded, then selected
        # (a conditional load would keep the loop from vectorising).
        r1, r2, r3, r4 = X[_at(src + 12, l)], X[_at(src + 13, l)], X[_at(src + 14, l)], X[_at(src + 15, l)]
        c1, c2, c3, c4 = X[_at(R_W, l)], X[_at(R_W + 1, l)], X[_at(R_W + 2, l)], X[_at(R_W + 3, l)]
        has_lag = lag > 0.0
        w1, w2, w3, w4 = _pick(has_lag, r1, c1), _pick(has_lag, r2, c2), _pick(has_lag, r3, c3), _pick(has_lag, r4, c4)
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        u1 = kl * (s1 + s2 + s3 + s4)
        tx = arm * kl * (s2 - s4)
        ty = arm * kl * (s3 - s1)
        tz = kd * (s1 - s2 + s3 - s4)
        wg = w1 - w2 + w3 - w4
        a = u1 * inv_mass
        sf, cf = X[_at(trig, l)], X[_at(trig + 1, l)]
        st, ct = X[_at(trig + 2, l)], X[_at(trig + 3, l)]
        sp, cp = X[_at(trig + 4, l)], X[_at(trig + 5, l)]
        X[_at(dst, l)] = X[_at(src + 3, l)]
        X[_at(dst + 1, l)] = X[_at(src + 4, l)]
        X[_at(dst + 2, l)] = X[_at(src + 5, l)]
        X[_at(dst + 3, l)] = (cp * st * cf + sp * sf) * a
        X[_at(dst + 4, l)] = (sp * st * cf - cp * sf) * a
        X[_at(dst + 5, l)] = ct * cf * a - g
        p, q, r = X[_at(src + 9, l)], X[_at(src + 10, l)], X[_at(src + 11, l)]
        ctk = ct if abs(ct) >= COS_THETA_FLOOR else (COS_THETA_FLOOR if ct >= 0.0 else -COS_THETA_FLOOR)
        b = (q * sf + r * cf) / ctk
        X[_at(dst + 6, l)] = p + b * st
        X[_at(dst + 7, l)] = q * cf - r * sf
        X[_at(dst + 8, l)] = b
        X[_at(dst + 9, l)] = ((iyy - izz) * q * r + ir * wg * q + tx) * inv_ixx
        X[_at(dst + 10, l)] = ((izz - ixx) * r * p - ir * wg * p + ty) * inv_iyy
        X[_at(dst + 11, l)] = ((ixx - iyy) * p * q + tz) * inv_izz
        X[_at(dst + 12, l)] = (X[_at(R_W, l)] - X[_at(src + 12, l)]) * inv_tau
        X[_at(dst + 13, l)] = (X[_at(R_W + 1, l)] - X[_at(src + 13, l)]) * inv_tau
        X[_at(dst + 14, l)] = (X[_at(R_W + 2, l)] - X[_at(src + 14, l)]) * inv_tau
        X[_at(dst + 15, l)] = (X[_at(R_W + 3, l)] - X[_at(src + 15, l)]) * inv_tau


@numba.njit(inline="always", **_FAST)
def _shift_trig(X, trig, angle, step, h, dst) -> None:  # noqa: ANN001
    """Rows dst = sin/cos of (angles + h * step) from their sines and cosines at trig."""
    for a in range(3):
        for l in range(LANES):
            d = h * X[_at(step + 6 + a, l)]
            d2 = d * d
            sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0))))
            cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0 * (1.0 - d2 / 90.0))))
            sa, ca = X[_at(trig + 2 * a, l)], X[_at(trig + 2 * a + 1, l)]
            X[_at(dst + 2 * a, l)] = sa * cd + ca * sd
            X[_at(dst + 2 * a + 1, l)] = ca * cd - sa * sd
    for a in range(3):
        for l in range(LANES):
            d = h * X[_at(step + 6 + a, l)]
            if abs(d) >= SHIFT_LIMIT:  # a violent tumble: the series would be inaccurate
                X[_at(dst + 2 * a, l)] = math.sin(X[_at(angle + 6 + a, l)] + d)
                X[_at(dst + 2 * a + 1, l)] = math.cos(X[_at(angle + 6 + a, l)] + d)


@numba.njit(inline="always", **_FAST)
def _stage(X, slope, h, dst, P) -> None:  # noqa: ANN001
    """Rows dst = f(S + h * slope): one RK4 stage."""
    for i in range(STATE_DIM):
        for l in range(LANES):
            X[_at(R_Y + i, l)] = X[_at(R_S + i, l)] + h * X[_at(slope + i, l)]
    _shift_trig(X, R_TRIG, R_S, slope, h, R_TRIG2)
    _derivative(X, R_Y, R_TRIG2, dst, P)


@numba.njit(inline="always", **_FAST)
def _rk4(X, P, dt) -> None:  # noqa: ANN001
    """One RK4 step of the state rows under the rotor commands (``dynamics.rk4_step``), and the
    sines and cosines shifted to the new angles."""
    w_max = P[P_WMAX]
    for i in range(4):
        for l in range(LANES):
            X[_at(R_W + i, l)] = min(max(X[_at(R_W + i, l)], 0.0), w_max)
    _derivative(X, R_S, R_TRIG, R_K1, P)
    _stage(X, R_K1, 0.5 * dt, R_K2, P)
    _stage(X, R_K2, 0.5 * dt, R_K3, P)
    _stage(X, R_K3, dt, R_K4, P)
    for i in range(3):
        for l in range(LANES):
            X[_at(R_ANGLE0 + i, l)] = X[_at(R_S + 6 + i, l)]
    for i in range(STATE_DIM):
        for l in range(LANES):
            k = X[_at(R_K1 + i, l)] + 2.0 * X[_at(R_K2 + i, l)] + 2.0 * X[_at(R_K3 + i, l)] + X[_at(R_K4 + i, l)]
            X[_at(R_S + i, l)] = X[_at(R_S + i, l)] + (dt / 6.0) * k
    if P[P_TAU] == 0.0:
        for i in range(4):
            for l in range(LANES):
                X[_at(R_S + 12 + i, l)] = X[_at(R_W + i, l)]
    # The angles' increments, as the slope row _shift_trig reads (h = 1): row K4 is free now.
    for i in range(3):
        for l in range(LANES):
            X[_at(R_K4 + 6 + i, l)] = X[_at(R_S + 6 + i, l)] - X[_at(R_ANGLE0 + i, l)]
    _shift_trig(X, R_TRIG, R_ANGLE0 - 6, R_K4, 1.0, R_TRIG2)
    for i in range(6):
        for l in range(LANES):
            X[_at(R_TRIG + i, l)] = X[_at(R_TRIG2 + i, l)]


# ------------------------------------------------------------------ the cascade, eqs. 25-34
@numba.njit(inline="always", **_FAST)
def _outer_loop(X, level, P, G, dt, tan_tilt) -> None:  # noqa: ANN001
    """The attitude references and thrust (eqs. 29-34) from the position or velocity command."""
    g, mass = P[P_G], P[P_MASS]
    lim, ki, vel_k = G[G_INT_LIM], G[G_KI], G[G_VEL_K]
    xy_k1, xy_k2, z_k1, z_k2 = G[G_XY_K1], G[G_XY_K2], G[G_Z_K1], G[G_Z_K2]
    min_az = G[G_MIN_THRUST] * g
    # The commanded acceleration (eq. 29, or P on velocity) waits in rows AX..AZ.
    if level == LEVEL_POSITION:
        for l in range(LANES):
            ex = X[_at(R_CMD, l)] - X[_at(R_S, l)]
            ey = X[_at(R_CMD + 1, l)] - X[_at(R_S + 1, l)]
            ez = X[_at(R_CMD + 2, l)] - X[_at(R_S + 2, l)]
            ix = min(max(X[_at(R_INT, l)] + ex * dt, -lim), lim)
            iy = min(max(X[_at(R_INT + 1, l)] + ey * dt, -lim), lim)
            iz = min(max(X[_at(R_INT + 2, l)] + ez * dt, -lim), lim)
            X[_at(R_INT, l)], X[_at(R_INT + 1, l)], X[_at(R_INT + 2, l)] = ix, iy, iz
            X[_at(R_AX, l)] = xy_k1 * ex + xy_k2 * (X[_at(R_CMD + 3, l)] - X[_at(R_S + 3, l)]) + ki * ix
            X[_at(R_AY, l)] = xy_k1 * ey + xy_k2 * (X[_at(R_CMD + 4, l)] - X[_at(R_S + 4, l)]) + ki * iy
            X[_at(R_AZ, l)] = z_k1 * ez + z_k2 * (X[_at(R_CMD + 5, l)] - X[_at(R_S + 5, l)]) + ki * iz
            X[_at(R_PSI_REF, l)] = X[_at(R_CMD + 6, l)]
    else:
        for l in range(LANES):
            X[_at(R_AX, l)] = vel_k * (X[_at(R_CMD, l)] - X[_at(R_S + 3, l)])
            X[_at(R_AY, l)] = vel_k * (X[_at(R_CMD + 1, l)] - X[_at(R_S + 4, l)])
            X[_at(R_AZ, l)] = vel_k * (X[_at(R_CMD + 2, l)] - X[_at(R_S + 5, l)])
            X[_at(R_PSI_REF, l)] = X[_at(R_CMD + 3, l)]
    for l in range(LANES):
        ax, ay, az = X[_at(R_AX, l)], X[_at(R_AY, l)], X[_at(R_AZ, l)]
        sp, cp = X[_at(R_TRIG + 4, l)], X[_at(R_TRIG + 5, l)]
        agx = ax * cp + ay * sp
        agy = -ax * sp + ay * cp
        agz = max(az + g, min_az)
        h = math.sqrt(agx * agx + agy * agy)  # bounded values: no need for hypot's overflow care
        hmax = agz * tan_tilt
        shrink = hmax / h if h > hmax else 1.0
        X[_at(R_AX, l)] = agx * shrink
        X[_at(R_AY, l)] = agy * shrink
        X[_at(R_AZ, l)] = agz
        ct, cf = X[_at(R_TRIG + 3, l)], X[_at(R_TRIG + 1, l)]
        X[_at(R_U1, l)] = agz * mass / max(ct * cf, TILT_COS_FLOOR)
    for l in range(LANES):  # scalar: atan2 has no vector version here
        agx, agy, agz = X[_at(R_AX, l)], X[_at(R_AY, l)], X[_at(R_AZ, l)]
        X[_at(R_TH_REF, l)] = math.atan2(agx, agz)
        # agz / cos(theta*) = hypot(agx, agz) since agz > 0: one transcendental fewer.
        X[_at(R_PHI_REF, l)] = math.atan2(-agy, math.sqrt(agx * agx + agz * agz))


@numba.njit(inline="always", **_FAST)
def _attitude_references(X, G) -> None:  # noqa: ANN001
    """LEVEL_ATTITUDE: thrust and (clipped) angles straight from the command."""
    tilt = G[G_MAX_TILT]
    for l in range(LANES):
        X[_at(R_U1, l)] = X[_at(R_CMD, l)]
        X[_at(R_PHI_REF, l)] = min(max(X[_at(R_CMD + 1, l)], -tilt), tilt)
        X[_at(R_TH_REF, l)] = min(max(X[_at(R_CMD + 2, l)], -tilt), tilt)
        X[_at(R_PSI_REF, l)] = X[_at(R_CMD + 3, l)]


@numba.njit(inline="always", **_FAST)
def _attitude_loop(X, P, G) -> None:  # noqa: ANN001
    """Torques from the linearised attitude loop (eqs. 25-28), then the mixer, into the W rows."""
    ixx, iyy, izz, ir = P[P_IXX], P[P_IYY], P[P_IZZ], P[P_IR]
    model = G[G_MODEL]
    exact = model == 2.0
    att_k1, att_k2, yaw_k1, yaw_k2 = G[G_ATT_K1], G[G_ATT_K2], G[G_YAW_K1], G[G_YAW_K2]
    cx, cy, cz = (iyy - izz) / ixx, (izz - ixx) / iyy, (ixx - iyy) / izz
    if model == 1.0:
        cx, cy, cz = 1.0 + cx, -1.0 + cy, 1.0 + cz
    two_pi = 2.0 * math.pi
    for l in range(LANES):
        phi, th, psi = X[_at(R_S + 6, l)], X[_at(R_S + 7, l)], X[_at(R_S + 8, l)]
        sf, cf = X[_at(R_TRIG, l)], X[_at(R_TRIG + 1, l)]
        st, ct = X[_at(R_TRIG + 2, l)], X[_at(R_TRIG + 3, l)]
        ctk = ct if abs(ct) >= 1e-6 else (1e-6 if ct >= 0.0 else -1e-6)
        p, q, r = X[_at(R_S + 9, l)], X[_at(R_S + 10, l)], X[_at(R_S + 11, l)]
        bq = q * sf + r * cf
        dphi, dth, dpsi = p + bq * st / ctk, q * cf - r * sf, bq / ctk
        wphi = att_k1 * (X[_at(R_PHI_REF, l)] - phi) - att_k2 * dphi
        wth = att_k1 * (X[_at(R_TH_REF, l)] - th) - att_k2 * dth
        e_psi = X[_at(R_PSI_REF, l)] - psi
        e_psi = e_psi - two_pi * np.floor((e_psi + math.pi) / two_pi)
        wpsi = yaw_k1 * e_psi - yaw_k2 * dpsi
        wg = X[_at(R_S + 12, l)] - X[_at(R_S + 13, l)] + X[_at(R_S + 14, l)] - X[_at(R_S + 15, l)]
        # "exact" (the inverse dynamics of eq. 42) or models (23)/(24): both computed, one
        # selected, so the loop has no branch to keep it from vectorising.
        ap = wphi - st * wpsi - ct * dth * dpsi
        aq = cf * wth + sf * ct * wpsi - sf * dphi * dth + cf * ct * dphi * dpsi - sf * st * dth * dpsi
        ar = -sf * wth + cf * ct * wpsi - cf * dphi * dth - sf * ct * dphi * dpsi - cf * st * dth * dpsi
        tx = ixx * ap - (iyy - izz) * q * r - ir * wg * q if exact else ixx * (wphi - cx * dth * dpsi) - ir * dth * wg
        ty = iyy * aq - (izz - ixx) * r * p + ir * wg * p if exact else iyy * (wth - cy * dphi * dpsi) + ir * dphi * wg
        tz = izz * ar - (ixx - iyy) * p * q if exact else izz * (wpsi - cz * dphi * dth)
        # The torques wait in the slope row K1 (free until the RK4 step) for the mixer.
        X[_at(R_K1, l)], X[_at(R_K1 + 1, l)], X[_at(R_K1 + 2, l)] = tx, ty, tz
    _mix(X, P)


@numba.njit(error_model="numpy", cache=True)  # no fast-math: saturated rotors must cancel to exactly 0
def _mix(X, P) -> None:  # noqa: ANN001
    """Rotor speed commands from u1 and the torques (``control.mix``), priority to thrust then
    roll/pitch. Per-rotor squared speeds s = b + (-y, x, y, -x) + z (1, -1, 1, -1): for a given
    roll/pitch (x, y) the yaw part z is feasible (all s in [0, smax]) on [z_lo, z_hi], an interval
    that is non-empty iff (x, y) is scaled by at most alpha below. So: thrust b first, then the
    largest (x, y) along its direction that some yaw admits, then z clipped to the interval."""
    kl, smax, arm_kl, kd = P[P_KL], P[P_WMAX] * P[P_WMAX], P[P_ARM] * P[P_KL], P[P_KD]
    for l in range(LANES):
        b = min(max(X[_at(R_U1, l)] / kl, 0.0), 4.0 * smax) / 4.0
        x = X[_at(R_K1, l)] / arm_kl / 2.0
        y = X[_at(R_K1 + 1, l)] / arm_kl / 2.0
        z = X[_at(R_K1 + 2, l)] / kd / 4.0 if kd > 0.0 else 0.0
        ax, ay = abs(x), abs(y)
        alpha = 1.0
        alpha = min(alpha, smax / (2.0 * ay)) if ay > 0.0 else alpha
        alpha = min(alpha, smax / (2.0 * ax)) if ax > 0.0 else alpha
        alpha = min(alpha, 2.0 * b / (ax + ay), 2.0 * (smax - b) / (ax + ay)) if ax + ay > 0.0 else alpha
        x, y, ax, ay = x * alpha, y * alpha, ax * alpha, ay * alpha
        z = min(max(z, max(ay - b, b + ax - smax)), min(smax - b - ay, b - ax))
        w1, w2, w3, w4 = b - y + z, b + x - z, b + y + z, b - x - z
        X[_at(R_W, l)] = 0.0 if w1 < MIX_ZERO * smax else math.sqrt(min(max(w1, 0.0), smax))
        X[_at(R_W + 1, l)] = 0.0 if w2 < MIX_ZERO * smax else math.sqrt(min(max(w2, 0.0), smax))
        X[_at(R_W + 2, l)] = 0.0 if w3 < MIX_ZERO * smax else math.sqrt(min(max(w3, 0.0), smax))
        X[_at(R_W + 3, l)] = 0.0 if w4 < MIX_ZERO * smax else math.sqrt(min(max(w4, 0.0), smax))


@numba.njit(inline="always", **_FAST)
def _controller(X, level, P, G, dt, tan_tilt) -> None:  # noqa: ANN001
    """The rotor commands (W rows) of the cascade at the command level (``rotor_commands``)."""
    if level == LEVEL_ROTOR:
        for i in range(4):
            for l in range(LANES):
                X[_at(R_W + i, l)] = X[_at(R_CMD + i, l)]
        return
    if level == LEVEL_ATTITUDE:
        _attitude_references(X, G)
    else:
        _outer_loop(X, level, P, G, dt, tan_tilt)
    _attitude_loop(X, P, G)


# ------------------------------------------------------------------ blocks of drones
@numba.njit(**_FAST)
def advance_range(state, integral, command, level, P, G, dt, n_sub, first, last) -> None:  # noqa: ANN001
    """Drones first..last-1 of `cascade.simulate`, LANES at a time (serial)."""
    X = np.zeros(N_ROWS * LANES)
    tan_tilt = math.tan(G[G_MAX_TILT])
    width = command.shape[1]
    for start in range(first, last, LANES):
        n = min(LANES, last - start)
        for l in range(LANES):
            k = start + min(l, n - 1)  # spare lanes fly a copy of the block's last drone
            for i in range(STATE_DIM):
                X[_at(R_S + i, l)] = state[k, i]
            for i in range(3):
                X[_at(R_INT + i, l)] = integral[k, i]
            for i in range(width):
                X[_at(R_CMD + i, l)] = command[k, i]
            for a in range(3):
                X[_at(R_TRIG + 2 * a, l)] = math.sin(state[k, 6 + a])
                X[_at(R_TRIG + 2 * a + 1, l)] = math.cos(state[k, 6 + a])
        for _ in range(n_sub):
            _controller(X, level, P, G, dt, tan_tilt)
            _rk4(X, P, dt)
        for l in range(n):
            for i in range(STATE_DIM):
                state[start + l, i] = X[_at(R_S + i, l)]
            for i in range(3):
                integral[start + l, i] = X[_at(R_INT + i, l)]
