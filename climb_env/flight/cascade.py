"""The cascade controller, eqs. 25-34 (SPEC §7), and the fused batched simulator.

One call of :func:`simulate` advances K drones in place by ``n_substeps`` physics
steps; at every substep it runs the controller for the command level, then one RK4
step of the full model (``dynamics``), in the SIMD kernel of ``flight.py``; the numpy
functions here (``rotor_commands``, ``reference.simulate``) are the readable
versions it is tested against. Command levels (one per call):

- ``LEVEL_POSITION`` (K, 7): p* (3), feed-forward v* (3), psi*  -> PD(+I) -> A (eq. 29)
- ``LEVEL_VELOCITY`` (K, 4): v* (3), psi*                       -> P on velocity -> A
- ``LEVEL_ATTITUDE`` (K, 4): u1 (N), phi*, theta*, psi*
- ``LEVEL_ROTOR``    (K, 4): rotor speed commands (rad/s), saturated to [0, w_max]

A gives u1, theta*, phi* (eqs. 30-34); the attitude loop linearises each axis to
eps'' = w (eqs. 25-26) with w = k1 e - k2 eps' (eq. 27, derivative on the measurement),
cancelling the couplings of model (23) "bouabdallah", model (24) "nadour", or all of
them ("exact", the inverse dynamics of eq. 42); the mixer inverts the rotor map.

Measured (tests/flight/test_control.py::linearisation_deviation, 0.4 rad roll/pitch at 1 Hz under a
3 rad/s yaw ramp, RMS gap to the designed linear loop): cancelling (24) tracks roll and pitch
3-4x better than (23) (0.006 vs 0.021 rad) but yaw worse (0.13 vs 0.022 rad), because (24)
holds only near phi = theta = 0; "exact" is best on every axis (< 0.001 rad). In gentle flight
(the paper's scenario, steps, slow circles) the three are indistinguishable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property

import numba
import numpy as np

from climb_env.flight.dynamics import N_PARAMS, STATE_DIM, QuadrotorParams, coupling_coefficients
from climb_env.geometry.angles import wrap_angle
# The command levels and the controller's constants live with the kernel that reads them
# (flight.py, with the gain vector's indices G_*); the levels are part of this module's interface.
from climb_env.flight.simd import (  # noqa: F401
    LANES, LEVEL_ATTITUDE, LEVEL_POSITION, LEVEL_ROTOR, LEVEL_VELOCITY, MIX_ZERO, N_GAINS, TILT_COS_FLOOR,
    advance_range,
)

COMMAND_WIDTH = (7, 4, 4, 4)
COUPLING_MODELS = ("bouabdallah", "nadour", "exact")

#: Above this many drones, the kernel runs on all cores (prange over chunks).
PARALLEL_MIN_DRONES = 256


@dataclass(frozen=True)
class CascadeGains:
    """Gains of the cascade; each loop is s^2 + k2 s + k1 (eq. 28).

    ``xy_*``/``z_*``: position loop (eq. 29); ``ki``: optional integral gain on the
    position error (1/s^3), its state clamped to +-``integral_limit`` (m s);
    ``vel_k``: the velocity-level P gain (1/s); ``att_*``: roll and pitch; ``yaw_*``;
    ``max_tilt``: the bound on phi*, theta* (rad); ``min_thrust_ratio``: Az + g is kept
    above this fraction of g (thrust never commanded to zero, eq. 33 stays regular).
    """

    xy_k1: float = 9.0
    xy_k2: float = 6.0
    z_k1: float = 9.0
    z_k2: float = 6.0
    ki: float = 0.0
    integral_limit: float = 2.0
    vel_k: float = 3.0
    att_k1: float = 225.0
    att_k2: float = 27.0
    yaw_k1: float = 9.0
    yaw_k2: float = 6.0
    max_tilt: float = 0.6
    min_thrust_ratio: float = 0.2
    coupling_model: str = "nadour"

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "coupling_model":
                if v not in COUPLING_MODELS:
                    raise ValueError(f"CascadeGains.coupling_model must be one of {COUPLING_MODELS}, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"CascadeGains.{f.name} must be a finite number, got {v!r}")
            if v < 0 or (v == 0 and f.name not in ("ki",)):
                raise ValueError(f"CascadeGains.{f.name} must be positive, got {v!r}")
        if not 0 < self.max_tilt < 1.3:
            raise ValueError(f"CascadeGains.max_tilt must be in (0, 1.3) rad, got {self.max_tilt}")
        if not 0 < self.min_thrust_ratio < 1:
            raise ValueError(f"CascadeGains.min_thrust_ratio must be in (0, 1), got {self.min_thrust_ratio}")
        # The inner loop must be faster than the outer one (§7): compare natural frequencies.
        if self.att_k1 <= max(self.xy_k1, self.z_k1):
            raise ValueError(
                f"CascadeGains.att_k1 = {self.att_k1}: the attitude loop (wn = {math.sqrt(self.att_k1):.3g}) "
                f"must be faster than the position loop (wn = {math.sqrt(max(self.xy_k1, self.z_k1)):.3g})"
            )

    @classmethod
    def from_bandwidth(
        cls,
        xy_wn: float = 3.0, xy_zeta: float = 1.0,
        z_wn: float = 3.0, z_zeta: float = 1.0,
        att_wn: float = 15.0, att_zeta: float = 0.9,
        yaw_wn: float = 3.0, yaw_zeta: float = 1.0,
        ki: float = 0.0, **kwargs: float | str,
    ) -> "CascadeGains":
        """k1 = wn^2, k2 = 2 zeta wn per loop (eq. 28). The velocity-level loop is first order,
        ``vel_k`` defaults to ``xy_wn``; other fields (``max_tilt``, ``coupling_model``, ...) by keyword."""
        for label, v in (("xy_wn", xy_wn), ("xy_zeta", xy_zeta), ("z_wn", z_wn), ("z_zeta", z_zeta),
                         ("att_wn", att_wn), ("att_zeta", att_zeta), ("yaw_wn", yaw_wn), ("yaw_zeta", yaw_zeta)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{label} must be a positive finite number, got {v!r}")
        kwargs.setdefault("vel_k", xy_wn)
        return cls(
            xy_k1=xy_wn**2, xy_k2=2 * xy_zeta * xy_wn, z_k1=z_wn**2, z_k2=2 * z_zeta * z_wn, ki=ki,
            att_k1=att_wn**2, att_k2=2 * att_zeta * att_wn, yaw_k1=yaw_wn**2, yaw_k2=2 * yaw_zeta * yaw_wn,
            **kwargs,
        )

    @cached_property
    def packed(self) -> np.ndarray:
        arr = np.array(
            [self.xy_k1, self.xy_k2, self.z_k1, self.z_k2, self.ki, self.integral_limit, self.vel_k,
             self.att_k1, self.att_k2, self.yaw_k1, self.yaw_k2, self.max_tilt, self.min_thrust_ratio,
             float(COUPLING_MODELS.index(self.coupling_model))],
            dtype=np.float64,
        )
        arr.setflags(write=False)
        return arr

    def pack(self) -> np.ndarray:
        """The float64 vector the numba kernel takes (see ``flight.G_*``)."""
        return self.packed


# ----------------------------------------------------------------------------- numpy reference


def mix(u1: np.ndarray, tau: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """Rotor speeds (K, 4) for thrust u1 (K,) and body torque tau (K, 3): the exact inverse of
    ``dynamics.rotor_wrench`` wherever that wrench is reachable, else saturated with priority
    thrust > roll/pitch > yaw (see ``_mix_nb``, the kernel's twin)."""
    kl, smax = params.kl, params.w_max**2
    b = np.clip(u1 / kl, 0.0, 4.0 * smax) / 4.0
    x = tau[:, 0] / (params.arm * kl) / 2.0
    y = tau[:, 1] / (params.arm * kl) / 2.0
    z = tau[:, 2] / params.kd / 4.0 if params.kd > 0 else np.zeros_like(b)
    ax, ay = np.abs(x), np.abs(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.minimum.reduce([
            np.ones_like(b), np.where(ay > 0, smax / (2 * ay), np.inf), np.where(ax > 0, smax / (2 * ax), np.inf),
            np.where(ax + ay > 0, 2 * b / (ax + ay), np.inf), np.where(ax + ay > 0, 2 * (smax - b) / (ax + ay), np.inf),
        ])
    x, y, ax, ay = x * alpha, y * alpha, ax * alpha, ay * alpha
    z_lo = np.maximum(ay - b, b + ax - smax)
    z_hi = np.minimum(smax - b - ay, b - ax)
    z = np.minimum(np.maximum(z, z_lo), z_hi)
    s = np.stack([b - y + z, b + x - z, b + y + z, b - x - z], -1)
    # A saturated rotor is 0 up to round-off; sqrt would blow that up to ~1e-5 rad/s.
    s = np.where(s < MIX_ZERO * smax, 0.0, s)
    return np.sqrt(np.clip(s, 0.0, smax))


def rotor_commands(
    state: np.ndarray, integral: np.ndarray, command: np.ndarray, level: int,
    params: QuadrotorParams, gains: CascadeGains, dt: float,
) -> np.ndarray:
    """Rotor commands (K, 4) of the cascade (eqs. 25-34), numpy; updates ``integral`` in place."""
    if level == LEVEL_ROTOR:
        return command[:, :4].copy()
    g, m = params.g, params.mass
    x, v, eul, w = state[:, 0:3], state[:, 3:6], state[:, 6:9], state[:, 9:12]
    phi, th, psi = eul[:, 0], eul[:, 1], eul[:, 2]
    if level in (LEVEL_POSITION, LEVEL_VELOCITY):
        if level == LEVEL_POSITION:
            e = command[:, 0:3] - x
            integral[:] = np.clip(integral + e * dt, -gains.integral_limit, gains.integral_limit)
            k1 = np.array([gains.xy_k1, gains.xy_k1, gains.z_k1])
            k2 = np.array([gains.xy_k2, gains.xy_k2, gains.z_k2])
            acc = k1 * e + k2 * (command[:, 3:6] - v) + gains.ki * integral
            psi_ref = command[:, 6]
        else:
            acc = gains.vel_k * (command[:, 0:3] - v)
            psi_ref = command[:, 3]
        # Eq. 33: A in the yaw frame R1, with gravity added to its vertical part.
        cp, sp = np.cos(psi), np.sin(psi)
        agx = acc[:, 0] * cp + acc[:, 1] * sp
        agy = -acc[:, 0] * sp + acc[:, 1] * cp
        agz = np.maximum(acc[:, 2] + g, gains.min_thrust_ratio * g)
        h = np.hypot(agx, agy)
        hmax = agz * math.tan(gains.max_tilt)
        shrink = np.where(h > hmax, hmax / np.where(h > 0, h, 1.0), 1.0)
        agx, agy = agx * shrink, agy * shrink
        th_ref = np.arctan2(agx, agz)
        phi_ref = np.arctan2(-agy, np.hypot(agx, agz))  # agz / cos(theta*), eq. 33
        u1 = agz * m / np.maximum(np.cos(th) * np.cos(phi), TILT_COS_FLOOR)
    else:
        u1 = command[:, 0]
        phi_ref = np.clip(command[:, 1], -gains.max_tilt, gains.max_tilt)
        th_ref = np.clip(command[:, 2], -gains.max_tilt, gains.max_tilt)
        psi_ref = command[:, 3]
    # Attitude loop (eqs. 26-27) on the exact Euler rates.
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(th), np.cos(th)
    ctk = np.where(np.abs(ct) < 1e-6, np.copysign(1e-6, ct), ct)
    p, q, r = w[:, 0], w[:, 1], w[:, 2]
    bq = q * sf + r * cf
    dphi, dth, dpsi = p + bq * st / ctk, q * cf - r * sf, bq / ctk
    wphi = gains.att_k1 * (phi_ref - phi) - gains.att_k2 * dphi
    wth = gains.att_k1 * (th_ref - th) - gains.att_k2 * dth
    wpsi = gains.yaw_k1 * wrap_angle(psi_ref - psi) - gains.yaw_k2 * dpsi
    wr = state[:, 12:16]
    wg = wr[:, 0] - wr[:, 1] + wr[:, 2] - wr[:, 3]
    ixx, iyy, izz, ir = params.Ixx, params.Iyy, params.Izz, params.Ir
    if gains.coupling_model == "exact":
        ap = wphi - st * wpsi - ct * dth * dpsi
        aq = cf * wth + sf * ct * wpsi - sf * dphi * dth + cf * ct * dphi * dpsi - sf * st * dth * dpsi
        ar = -sf * wth + cf * ct * wpsi - cf * dphi * dth - sf * ct * dphi * dpsi - cf * st * dth * dpsi
        tau = np.stack([ixx * ap - (iyy - izz) * q * r - ir * wg * q,
                        iyy * aq - (izz - ixx) * r * p + ir * wg * p,
                        izz * ar - (ixx - iyy) * p * q], -1)
    else:
        cx, cy, cz = coupling_coefficients(gains.coupling_model, params)
        tau = np.stack([ixx * (wphi - cx * dth * dpsi) - ir * dth * wg,
                        iyy * (wth - cy * dphi * dpsi) + ir * dphi * wg,
                        izz * (wpsi - cz * dphi * dth)], -1)
    return mix(u1, tau, params)


# ----------------------------------------------------------------------------- numba kernel


@numba.njit(cache=True, parallel=True)
def _advance_parallel(state, integral, command, level, P, G, dt, n_sub, n_chunks) -> None:  # noqa: ANN001
    K = state.shape[0]
    blocks = (K + LANES - 1) // LANES
    for c in numba.prange(n_chunks):
        # Chunks of whole lane blocks: no block is split (and padded) between two threads.
        first, last = (c * blocks // n_chunks) * LANES, min(((c + 1) * blocks // n_chunks) * LANES, K)
        advance_range(state, integral, command, level, P, G, dt, n_sub, first, last)


@numba.njit(cache=True)
def _first_nonfinite_row(a) -> int:  # noqa: ANN001
    for k in range(a.shape[0]):
        for i in range(a.shape[1]):
            if not math.isfinite(a[k, i]):
                return k
    return -1


@numba.njit(cache=True)
def _check_and_advance(state, integral, command, level, P, G, dt, n_sub) -> tuple[int, int]:  # noqa: ANN001
    """Serial path with the finiteness checks in the same call (a call costs ~0.4 us at K = 5):
    (which array is bad: 0 state, 1 command, 2 integral, -1 none; its first bad row)."""
    bad = _first_nonfinite_row(state)
    if bad >= 0:
        return 0, bad
    bad = _first_nonfinite_row(command)
    if bad >= 0:
        return 1, bad
    bad = _first_nonfinite_row(integral)
    if bad >= 0:
        return 2, bad
    advance_range(state, integral, command, level, P, G, dt, n_sub, 0, state.shape[0])
    return -1, -1


def _as_packed(obj: object, cls: type, n: int, name: str) -> np.ndarray:
    if isinstance(obj, cls):
        return obj.packed  # type: ignore[attr-defined]
    if isinstance(obj, np.ndarray) and obj.shape == (n,) and obj.dtype == np.float64:
        return obj
    raise ValueError(f"{name} must be a {cls.__name__} or its pack() ({n} float64), got {type(obj).__name__}")


def simulate(
    state: np.ndarray, integral: np.ndarray, command: np.ndarray, level: int,
    params: QuadrotorParams | np.ndarray, gains: CascadeGains | np.ndarray, dt: float, n_substeps: int,
) -> None:
    """Advance K drones in place by ``n_substeps`` steps of dt: controller (eqs. 25-34) then
    RK4 of eqs. 18-20 at every substep. ``state`` (K, 16) and ``integral`` (K, 3) are
    C-contiguous float64 and are updated in place; ``command`` is (K, 7) at LEVEL_POSITION,
    (K, 4) otherwise, held over the call. Raises ValueError naming a bad argument."""
    P = _as_packed(params, QuadrotorParams, N_PARAMS, "params")
    G = _as_packed(gains, CascadeGains, N_GAINS, "gains")
    if level not in (LEVEL_POSITION, LEVEL_VELOCITY, LEVEL_ATTITUDE, LEVEL_ROTOR):
        raise ValueError(f"level must be one of LEVEL_POSITION..LEVEL_ROTOR (0-3), got {level!r}")
    for name, arr, width in (("state", state, STATE_DIM), ("integral", integral, 3),
                             ("command", command, COMMAND_WIDTH[level])):
        if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 2 or arr.shape[1] != width:
            raise ValueError(f"{name} must be a float64 (K, {width}) array, got "
                             f"{getattr(arr, 'dtype', type(arr))} {getattr(arr, 'shape', '')}")
    K = state.shape[0]
    if integral.shape[0] != K or command.shape[0] != K:
        raise ValueError(f"integral and command must have K = {K} rows, got {integral.shape[0]}, {command.shape[0]}")
    if not (state.flags.c_contiguous and integral.flags.c_contiguous):
        raise ValueError("state and integral must be C-contiguous (they are updated in place)")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if isinstance(n_substeps, bool) or not isinstance(n_substeps, (int, np.integer)) or n_substeps < 1:
        raise ValueError(f"n_substeps must be a positive integer, got {n_substeps!r}")
    if K >= PARALLEL_MIN_DRONES:
        for name, arr in (("state", state), ("command", command), ("integral", integral)):
            bad = _first_nonfinite_row(arr)
            if bad >= 0:
                raise ValueError(f"{name} holds NaN or inf (drone {bad})")
        advance(state, integral, command, level, P, G, float(dt), int(n_substeps))
    else:
        which, bad = _check_and_advance(state, integral, command, level, P, G, float(dt), int(n_substeps))
        if which >= 0:
            raise ValueError(f"{('state', 'command', 'integral')[which]} holds NaN or inf (drone {bad})")


def advance(state: np.ndarray, integral: np.ndarray, command: np.ndarray, level: int, P: np.ndarray,
            G: np.ndarray, dt: float, n_substeps: int) -> None:
    """`simulate` without its argument checks, on packed parameters and gains: for a caller whose
    arrays are valid by construction (the batched core, every step). Serial below
    PARALLEL_MIN_DRONES drones, on all cores above."""
    K = state.shape[0]
    if K >= PARALLEL_MIN_DRONES:
        n_chunks = min((K + LANES - 1) // LANES, 8 * numba.get_num_threads())
        _advance_parallel(state, integral, command, level, P, G, dt, n_substeps, n_chunks)
    else:
        advance_range(state, integral, command, level, P, G, dt, n_substeps, 0, K)
