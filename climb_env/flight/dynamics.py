"""Quadrotor rigid-body dynamics, eqs. 18-20 (SPEC §5), and the appendix models (§6).

State layout, one row per drone, shape (K, 16), float64:

- ``POS``    world position (x, y, z), m
- ``VEL``    world velocity, m/s
- ``EULER``  ZYX Euler angles ordered (phi, theta, psi), rad; R = Rz(psi) Ry(theta) Rx(phi)
- ``RATES``  body angular rates (p, q, r), rad/s
- ``ROTORS`` rotor speeds (w1..w4), rad/s: the motor-lag state

Rotor layout and spin convention (the paper's "+" frame, eq. 20 and its u2-u4):
rotor 1 at +x (front), 2 at +y (left), 3 at -x (back), 4 at -y (right), each at
distance ``arm`` from the centre. Rotors 1 and 3 spin clockwise seen from above
(angular momentum along -z_body), 2 and 4 counter-clockwise. With that choice

- u1 = kl (w1^2 + w2^2 + w3^2 + w4^2)
- tau_x = arm kl (w2^2 - w4^2), tau_y = arm kl (w3^2 - w1^2)
- tau_z = kd (w1^2 - w2^2 + w3^2 - w4^2)   (a clockwise rotor's drag yaws the body ccw)
- tau_g = Ir w_g (q, -p, 0), w_g = w1 - w2 + w3 - w4, which is exactly
  -w x h for the rotors' angular momentum h = -Ir w_g e3: the same convention.

The reaction torque of accelerating rotors (Ir dw_g/dt about z) is neglected, as
in eqs. 19-20. Rotor speeds are saturated to [0, w_max]; with
``motor_time_constant > 0`` they follow the command through a first-order lag,
with 0 they equal the saturated command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np


POS = slice(0, 3)
VEL = slice(3, 6)
EULER = slice(6, 9)
RATES = slice(9, 12)
ROTORS = slice(12, 16)
STATE_DIM = 16

#: Indices of the packed parameter vector (``QuadrotorParams.pack()``).
#: The P_INV_* entries are reciprocals (1/tau is 0 without lag): the kernel multiplies, since
#: divisions dominated its arithmetic.
(P_MASS, P_IXX, P_IYY, P_IZZ, P_IR, P_ARM, P_KL, P_KD, P_WMAX, P_TAU, P_G,
 P_INV_MASS, P_INV_IXX, P_INV_IYY, P_INV_IZZ, P_INV_TAU) = range(16)
N_PARAMS = 16

#: Floor on |cos theta| in the Euler-rate kinematics: theta = +-pi/2 is the ZYX
#: singularity; the controller keeps tilt far from it, this only prevents inf.
COS_THETA_FLOOR = 1e-6
#: LLVM fast-math flags for the kernels: reassociation and contraction, but NaN/inf
#: semantics kept (a NaN must never be optimised away).
KERNEL_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of one quadrotor (eqs. 18-20). Defaults: AscTec
    Hummingbird as modelled in ETH's RotorS (preset ``hummingbird``; the presets are loaded by
    ``climb_env.config.presets``).

    Raises ValueError naming the field if a value is non-finite or out of range.
    """

    mass: float = 0.68  #: kg
    Ixx: float = 0.007  #: kg m^2
    Iyy: float = 0.007  #: kg m^2
    Izz: float = 0.012  #: kg m^2
    Ir: float = 7.66875e-6  #: rotor (propeller + bell) inertia about its axis, kg m^2
    arm: float = 0.17  #: centre-to-rotor distance d, m
    kl: float = 8.54858e-6  #: lift coefficient, N / (rad/s)^2
    kd: float = 1.3677728e-7  #: rotor drag-torque coefficient, N m / (rad/s)^2
    w_max: float = 838.0  #: max rotor speed, rad/s
    motor_time_constant: float = 0.0125  #: s; 0 = no motor lag
    g: float = 9.81  #: m/s^2
    name: str = "hummingbird"

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"QuadrotorParams.{f.name} must be a finite number, got {v!r}")
            lower_ok = v >= 0 if f.name in ("Ir", "kd", "motor_time_constant") else v > 0
            if not lower_ok:
                raise ValueError(f"QuadrotorParams.{f.name} must be positive, got {v!r}")
        # The inertia of a rigid body obeys the triangle inequality.
        ixx, iyy, izz = self.Ixx, self.Iyy, self.Izz
        if ixx > iyy + izz or iyy > ixx + izz or izz > ixx + iyy:
            raise ValueError(f"QuadrotorParams.Izz: inertia ({ixx}, {iyy}, {izz}) violates the triangle inequality")
        if self.hover_rotor_speed >= self.w_max:
            raise ValueError(
                f"QuadrotorParams.w_max = {self.w_max} rad/s cannot lift the mass: hover needs "
                f"{self.hover_rotor_speed:.1f} rad/s"
            )

    @property
    def hover_rotor_speed(self) -> float:
        """The rotor speed at which 4 kl w^2 = m g."""
        return math.sqrt(self.mass * self.g / (4.0 * self.kl))

    @property
    def max_thrust(self) -> float:
        """4 kl w_max^2, N."""
        return 4.0 * self.kl * self.w_max**2

    @cached_property
    def packed(self) -> np.ndarray:
        """The parameters as a read-only float64 vector, indexed by ``P_*``."""
        arr = np.array(
            [self.mass, self.Ixx, self.Iyy, self.Izz, self.Ir, self.arm, self.kl, self.kd,
             self.w_max, self.motor_time_constant, self.g, 1.0 / self.mass, 1.0 / self.Ixx, 1.0 / self.Iyy,
             1.0 / self.Izz, 1.0 / self.motor_time_constant if self.motor_time_constant > 0 else 0.0],
            dtype=np.float64,
        )
        arr.setflags(write=False)
        return arr

    def pack(self) -> np.ndarray:
        """The float64 vector the numba kernels take (see ``P_*``)."""
        return self.packed


def substeps_per_control(control_dt: float, physics_dt: float) -> int:
    """The integer number of physics steps per control step; raises if it is not one."""
    for label, v in (("control_dt", control_dt), ("physics_dt", physics_dt)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{label} must be a positive finite number, got {v!r}")
    n = round(control_dt / physics_dt)
    if n < 1 or abs(n * physics_dt - control_dt) > 1e-9 * control_dt:
        raise ValueError(
            f"physics_dt = {physics_dt} must divide control_dt = {control_dt} "
            f"(ratio {control_dt / physics_dt:.6g} is not an integer)"
        )
    return int(n)


def hover_state(positions: np.ndarray, yaws: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """(K, 16) states hovering at rest at ``positions`` (K, 3) with yaw ``yaws`` (K,)."""
    pos = np.asarray(positions, dtype=np.float64)
    yaw = np.asarray(yaws, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must be (K, 3), got {pos.shape}")
    if yaw.shape != (pos.shape[0],):
        raise ValueError(f"yaws must be ({pos.shape[0]},), got {yaw.shape}")
    if not (np.isfinite(pos).all() and np.isfinite(yaw).all()):
        raise ValueError("positions and yaws must be finite")
    state = np.zeros((pos.shape[0], STATE_DIM))
    state[:, POS] = pos
    state[:, EULER][:, 2] = yaw
    state[:, ROTORS] = params.hover_rotor_speed
    return state


# ----------------------------------------------------------------------------- numpy reference


def rotation_matrix(euler: np.ndarray) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi) for (..., 3) (phi, theta, psi); eq. 35 / MATLAB eul2rotm."""
    phi, th, psi = euler[..., 0], euler[..., 1], euler[..., 2]
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    return np.stack(
        [
            np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], -1),
            np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], -1),
            np.stack([-st, ct * sf, ct * cf], -1),
        ],
        -2,
    )


def euler_rates_from_body(euler: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """Exact ZYX kinematics: (phi', theta', psi') from body rates (p, q, r)."""
    phi, th = euler[..., 0], euler[..., 1]
    sf, cf = np.sin(phi), np.cos(phi)
    ct = np.cos(th)
    ct = np.where(np.abs(ct) < COS_THETA_FLOOR, np.copysign(COS_THETA_FLOOR, ct), ct)
    p, q, r = rates[..., 0], rates[..., 1], rates[..., 2]
    a = q * sf + r * cf
    return np.stack([p + a * np.sin(th) / ct, q * cf - r * sf, a / ct], -1)


def body_rates_from_euler(euler: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """Exact ZYX kinematics: body rates w = W(phi, theta) (phi', theta', psi') (eq. 35)."""
    phi, th = euler[..., 0], euler[..., 1]
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(th), np.cos(th)
    dphi, dth, dpsi = euler_rates[..., 0], euler_rates[..., 1], euler_rates[..., 2]
    return np.stack([dphi - st * dpsi, cf * dth + sf * ct * dpsi, -sf * dth + cf * ct * dpsi], -1)


def body_accel_from_euler(euler: np.ndarray, euler_rates: np.ndarray, euler_accel: np.ndarray) -> np.ndarray:
    """w' = W eps'' + W' eps', the exact time derivative of ``body_rates_from_euler``."""
    phi, th = euler[..., 0], euler[..., 1]
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(th), np.cos(th)
    df, dt_, dp = euler_rates[..., 0], euler_rates[..., 1], euler_rates[..., 2]
    af, at, ap = euler_accel[..., 0], euler_accel[..., 1], euler_accel[..., 2]
    return np.stack(
        [
            af - st * ap - ct * dt_ * dp,
            cf * at + sf * ct * ap - sf * df * dt_ + cf * ct * df * dp - sf * st * dt_ * dp,
            -sf * at + cf * ct * ap - cf * df * dt_ - sf * ct * df * dp - cf * st * dt_ * dp,
        ],
        -1,
    )


def rotor_wrench(rotor_speeds: np.ndarray, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """(u1 (K,), tau (K, 3)) from rotor speeds (K, 4): the rotor map under eq. 20."""
    s = rotor_speeds**2
    kl, d = params.kl, params.arm
    u1 = kl * s.sum(axis=-1)
    tau = np.stack(
        [d * kl * (s[..., 1] - s[..., 3]), d * kl * (s[..., 2] - s[..., 0]),
         params.kd * (s[..., 0] - s[..., 1] + s[..., 2] - s[..., 3])],
        -1,
    )
    return u1, tau


def gyro_speed(rotor_speeds: np.ndarray) -> np.ndarray:
    """w_g = w1 - w2 + w3 - w4 (eq. 20)."""
    return rotor_speeds[..., 0] - rotor_speeds[..., 1] + rotor_speeds[..., 2] - rotor_speeds[..., 3]


def rigid_body_accel(rates: np.ndarray, tau: np.ndarray, w_g: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """w' = I^-1 (-w x I w + tau + tau_g), tau_g = Ir w_g (q, -p, 0) (eqs. 19-20)."""
    p, q, r = rates[..., 0], rates[..., 1], rates[..., 2]
    ixx, iyy, izz, ir = params.Ixx, params.Iyy, params.Izz, params.Ir
    return np.stack(
        [((iyy - izz) * q * r + ir * w_g * q + tau[..., 0]) / ixx,
         ((izz - ixx) * r * p - ir * w_g * p + tau[..., 1]) / iyy,
         ((ixx - iyy) * p * q + tau[..., 2]) / izz],
        -1,
    )


def state_derivative(state: np.ndarray, rotor_cmd: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """ds/dt of the full model (eqs. 18-20) for (K, 16) states and (K, 4) rotor commands."""
    cmd = np.clip(rotor_cmd, 0.0, params.w_max)
    lag = params.motor_time_constant
    w_rot = state[:, ROTORS] if lag > 0 else cmd
    u1, tau = rotor_wrench(w_rot, params)
    euler, rates = state[:, EULER], state[:, RATES]
    out = np.empty_like(state)
    out[:, POS] = state[:, VEL]
    # m p'' = R e3 u1 - m g e3 (eq. 18): R e3 is R's third column.
    out[:, VEL] = rotation_matrix(euler)[..., :, 2] * (u1 / params.mass)[:, None]
    out[:, 5] -= params.g
    out[:, EULER] = euler_rates_from_body(euler, rates)
    out[:, RATES] = rigid_body_accel(rates, tau, gyro_speed(w_rot), params)
    out[:, ROTORS] = (cmd - state[:, ROTORS]) / lag if lag > 0 else 0.0
    return out


def rk4_step(state: np.ndarray, rotor_cmd: np.ndarray, params: QuadrotorParams, dt: float) -> np.ndarray:
    """One classical RK4 step of ``state_derivative`` with the command held (zero-order hold)."""
    k1 = state_derivative(state, rotor_cmd, params)
    k2 = state_derivative(state + 0.5 * dt * k1, rotor_cmd, params)
    k3 = state_derivative(state + 0.5 * dt * k2, rotor_cmd, params)
    k4 = state_derivative(state + dt * k3, rotor_cmd, params)
    new = state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if params.motor_time_constant == 0:
        new[:, ROTORS] = np.clip(rotor_cmd, 0.0, params.w_max)
    return new


# ----------------------------------------------------------------------------- appendix (§6)

APPROX_MODELS = ("bouabdallah", "nadour")


def coupling_coefficients(model: str, params: QuadrotorParams) -> tuple[float, float, float]:
    """The coefficients of theta'psi', phi'psi', phi'theta' in eq. 23 or eq. 24."""
    cx = (params.Iyy - params.Izz) / params.Ixx
    cy = (params.Izz - params.Ixx) / params.Iyy
    cz = (params.Ixx - params.Iyy) / params.Izz
    if model == "bouabdallah":
        return cx, cy, cz
    if model == "nadour":
        return 1.0 + cx, -1.0 + cy, 1.0 + cz
    raise ValueError(f"model must be one of {APPROX_MODELS}, got {model!r}")


def approx_euler_accel(
    model: str, euler_rates: np.ndarray, torque: np.ndarray, params: QuadrotorParams, w_g: float | np.ndarray = 0.0
) -> np.ndarray:
    """Euler accelerations (phi'', theta'', psi'') of eq. 23 ("bouabdallah") or eq. 24
    ("nadour"), for (..., 3) Euler rates and body torques tau in N m (tau_x = d u2 ...)."""
    cx, cy, cz = coupling_coefficients(model, params)
    df, dt_, dp = euler_rates[..., 0], euler_rates[..., 1], euler_rates[..., 2]
    ir = params.Ir
    return np.stack(
        [cx * dt_ * dp + ir / params.Ixx * dt_ * w_g + torque[..., 0] / params.Ixx,
         cy * df * dp - ir / params.Iyy * df * w_g + torque[..., 1] / params.Iyy,
         cz * df * dt_ + torque[..., 2] / params.Izz],
        -1,
    )


def inverse_dynamics_torque(
    euler: np.ndarray, euler_rates: np.ndarray, euler_accel: np.ndarray, params: QuadrotorParams,
    w_g: float | np.ndarray = 0.0,
) -> np.ndarray:
    """The exact body torque producing ``euler_accel`` (eq. 42): tau = w x I w + I w' - tau_g,
    with w, w' from the exact ZYX kinematics (the same w as [w]x = R^T R')."""
    w = body_rates_from_euler(euler, euler_rates)
    dw = body_accel_from_euler(euler, euler_rates, euler_accel)
    inertia = np.array([params.Ixx, params.Iyy, params.Izz])
    tau_g = params.Ir * np.asarray(w_g)[..., None] * np.stack([w[..., 1], -w[..., 0], np.zeros_like(w[..., 0])], -1)
    return np.cross(w, inertia * w) + inertia * dw - tau_g


def appendix_validation_errors(
    t: np.ndarray, params: QuadrotorParams, w_g: float = 0.0
) -> dict[str, np.ndarray]:
    """The squared errors of Fig. 14 (eq. 43 experiment) at times ``t``.

    eps*(t) = (1, 1, 1) 0.1 atan(150 (t - 0.5)) for every Euler angle; tau* from the exact
    inverse dynamics (eq. 42); each model (eq. 23 "bouabdallah" -> keys ``*_b``, eq. 24
    "nadour" -> ``*_c``) gets eps*' and tau*; E = (eps*'' - eps'')^2 per angle. Keys:
    ``E_phi_b, E_theta_b, E_psi_b, E_phi_c, E_theta_c, E_psi_c``.
    """
    t = np.asarray(t, dtype=np.float64)
    u = 150.0 * (t - 0.5)
    f = 0.1 * np.arctan(u)
    df = 0.1 * 150.0 / (1.0 + u * u)
    ddf = -0.1 * 150.0**2 * 2.0 * u / (1.0 + u * u) ** 2
    eul, rates, acc = (np.repeat(x[..., None], 3, axis=-1) for x in (f, df, ddf))
    tau = inverse_dynamics_torque(eul, rates, acc, params, w_g)
    out = {}
    for model, tag in (("bouabdallah", "b"), ("nadour", "c")):
        err = (acc - approx_euler_accel(model, rates, tau, params, w_g)) ** 2
        for i, name in enumerate(("phi", "theta", "psi")):
            out[f"E_{name}_{tag}"] = err[..., i]
    return out
