"""Tests of the cascade controller (eqs. 25-34), the mixer and the fused kernel."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from climb_env.config.presets import load_quadrotor_params
from climb_env.flight import reference
from climb_env.geometry.angles import wrap_angle
from climb_env.flight.cascade import (
    COUPLING_MODELS, LEVEL_ATTITUDE, LEVEL_POSITION, LEVEL_ROTOR, LEVEL_VELOCITY, PARALLEL_MIN_DRONES,
    CascadeGains, advance_range, mix, simulate,
)
from climb_env.flight.dynamics import (
    EULER, RATES, ROTORS, VEL, QuadrotorParams, hover_state, rotor_wrench,
)

P = QuadrotorParams()
G = CascadeGains()
CONTROL_DT, DT = 0.02, 0.002
N_SUB = round(CONTROL_DT / DT)


def fly(cmd_at, T: float, params=P, gains=G, dt=DT, yaw0=0.0, level=LEVEL_POSITION):  # noqa: ANN001, ANN201
    """Run one drone from hover at (0, 0, 20); cmd_at(t) gives the command; returns (t, states)."""
    s = hover_state(np.array([[0.0, 0.0, 20.0]]), np.array([yaw0]), params)
    integ = np.zeros((1, 3))
    n_sub = round(CONTROL_DT / dt)
    ts, xs = [], []
    for k in range(round(T / CONTROL_DT)):
        simulate(s, integ, np.atleast_2d(cmd_at(k * CONTROL_DT)), level, params, gains, dt, n_sub)
        ts.append((k + 1) * CONTROL_DT)
        xs.append(s[0].copy())
    return np.array(ts), np.array(xs)


def settling(t: np.ndarray, y: np.ndarray, target: float, step: float) -> tuple[float, float]:
    """(2 % settling time, overshoot in % of the step)."""
    outside = np.nonzero(np.abs(y - target) > 0.02 * abs(step))[0]
    ts = t[outside[-1] + 1] if len(outside) else 0.0
    over = max(0.0, np.max((y - target) * np.sign(step))) / abs(step) * 100
    return float(ts), float(over)


# ---------------------------------------------------------------- mixer


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, P.w_max), min_size=4, max_size=4))
def test_mixer_inverts_the_rotor_map(w: list[float]) -> None:
    w = np.array([w])
    u1, tau = rotor_wrench(w, P)
    np.testing.assert_allclose(mix(u1, tau, P) ** 2, w**2, atol=1e-7 * P.w_max**2)


def test_mixer_priority_thrust_then_roll_pitch_then_yaw() -> None:
    u_h = P.mass * P.g
    cases = np.array([[u_h, 0.0, 0.0, 5.0], [u_h, 3.0, -1.0, 1.0], [10 * P.max_thrust, 0.2, 0.0, 0.0]])
    w = mix(cases[:, 0], cases[:, 1:], P)
    assert np.all((w >= 0) & (w <= P.w_max))
    u1, tau = rotor_wrench(w, P)
    # Huge yaw at hover thrust: thrust and (zero) roll/pitch kept exactly, yaw reduced.
    assert u1[0] == pytest.approx(u_h, rel=1e-12)
    np.testing.assert_allclose(tau[0, :2], 0.0, atol=1e-12)
    assert 0 < tau[0, 2] < 5.0
    # Huge roll/pitch: thrust kept, (tx, ty) scaled along its direction as far as any yaw allows.
    assert u1[1] == pytest.approx(u_h, rel=1e-12)
    assert tau[1, 0] / tau[1, 1] == pytest.approx(-3.0, rel=1e-9) and abs(tau[1, 0]) < 3.0
    bigger = mix(np.array([u_h]), tau[1:2, :] * [[1.01, 1.01, 1.0]], P)
    assert not np.allclose(rotor_wrench(bigger, P)[1][0, :2], tau[1, :2] * 1.01)
    # Thrust beyond the rotors' limit: every rotor at w_max.
    np.testing.assert_allclose(w[2], P.w_max)


# ---------------------------------------------------------------- closed loop


@pytest.mark.parametrize("preset", ["hummingbird", "iris"])
@pytest.mark.parametrize("model", ["bouabdallah", "nadour"])
@pytest.mark.parametrize("axis", [0, 1])
def test_lateral_step_settles(model: str, axis: int, preset: str) -> None:
    gains = dataclasses.replace(G, coupling_model=model)
    target = np.array([0.0, 0.0, 20.0])
    target[axis] = 5.0
    t, x = fly(lambda _t: np.r_[target, 0, 0, 0, 0.0], 6.0, params=load_quadrotor_params(preset), gains=gains)
    ts, over = settling(t, x[:, axis], 5.0, 5.0)
    assert ts < 3.0 and over < 10.0
    assert np.abs(x[:, 2] - 20.0).max() < 0.05  # altitude held during the step


def test_position_hold_at_hover_does_not_drift_for_60_s() -> None:
    s0 = hover_state(np.array([[3.0, -1.0, 20.0]]), np.array([0.7]), P)
    s, integ = s0.copy(), np.zeros((1, 3))
    gains = dataclasses.replace(G, ki=0.5)
    simulate(s, integ, np.array([[3.0, -1.0, 20.0, 0, 0, 0, 0.7]]), LEVEL_POSITION, P, gains, DT, 30000)
    np.testing.assert_allclose(s, s0, atol=1e-9)


def test_yaw_step_settles() -> None:
    t, x = fly(lambda _t: np.array([0, 0, 20.0, 0, 0, 0, np.pi / 2]), 5.0)
    ts, over = settling(t, x[:, 8], np.pi / 2, np.pi / 2)
    assert ts < 3.0 and over < 10.0


def test_yaw_takes_the_short_way_round() -> None:
    t, x = fly(lambda _t: np.array([0, 0, 20.0, 0, 0, 0, -3.0]), 5.0, yaw0=3.0)
    assert abs(wrap_angle(x[-1, 8] + 3.0)) < 1e-3
    assert np.all(x[:, 8] > 2.9)  # crossed +pi (unwrapped yaw grows), never swung through 0


@pytest.mark.parametrize("model", ["bouabdallah", "nadour"])
def test_circle_tracking(model: str) -> None:
    R, v = 2.0, 0.5
    om = v / R

    def cmd(t: float) -> np.ndarray:
        t = t + CONTROL_DT  # the command holds over the coming control step
        return np.array([R * np.cos(om * t) - R, R * np.sin(om * t), 20.0,
                         -v * np.sin(om * t), v * np.cos(om * t), 0.0, om * t + np.pi / 2])

    t, x = fly(cmd, 20.0, gains=dataclasses.replace(G, coupling_model=model))
    ref = np.array([cmd(tk - CONTROL_DT)[:3] for tk in t])
    err = np.linalg.norm(x[:, :3] - ref, axis=1)
    assert err.max() < 0.1  # including the start from rest under a moving set point
    assert err[t > 5].max() < 0.03


@pytest.mark.parametrize("rate_hz", [100, 200, 250, 500, 1000])
def test_stable_across_physics_rates(rate_hz: int) -> None:
    t, x = fly(lambda _t: np.array([5.0, -3.0, 22.0, 0, 0, 0, 1.0]), 8.0, dt=1.0 / rate_hz)
    assert np.isfinite(x).all()
    np.testing.assert_allclose(x[-1, :3], [5.0, -3.0, 22.0], atol=0.02)
    assert np.abs(x[:, 6:8]).max() <= G.max_tilt + 0.1
    assert np.abs(x[-50:, VEL]).max() < 0.05


def test_integral_action_is_clamped() -> None:
    gains = dataclasses.replace(G, ki=2.0, integral_limit=0.5)
    s = hover_state(np.array([[0.0, 0.0, 20.0]]), np.zeros(1), P)
    integ = np.zeros((1, 3))
    simulate(s, integ, np.array([[1e3, 0, 20.0, 0, 0, 0, 0]]), LEVEL_POSITION, P, gains, DT, 500)
    assert integ[0, 0] == pytest.approx(0.5) and np.isfinite(s).all()


def linearisation_deviation(model: str) -> np.ndarray:
    """RMS gap between the attitude and the designed linear loop eps'' = k1 e - k2 eps' (eqs. 26-28),
    for a fast roll/pitch oscillation under a 3 rad/s yaw ramp, no motor lag."""
    params = dataclasses.replace(P, motor_time_constant=0.0)
    gains = dataclasses.replace(G, coupling_model=model)
    k1 = np.array([gains.att_k1, gains.att_k1, gains.yaw_k1])
    k2 = np.array([gains.att_k2, gains.att_k2, gains.yaw_k2])
    s = hover_state(np.array([[0.0, 0.0, 20.0]]), np.zeros(1), params)
    x, v, dt, dev = np.zeros(3), np.zeros(3), 0.001, []
    for k in range(1200):
        t = 0.005 * k
        ref = np.array([0.4 * np.sin(2 * np.pi * t), 0.4 * np.sin(2 * np.pi * t + 1), 3.0 * t])
        u1 = params.mass * params.g / (np.cos(ref[0]) * np.cos(ref[1]))
        simulate(s, np.zeros((1, 3)), np.array([[u1, ref[0], ref[1], wrap_angle(ref[2])]]),
                 LEVEL_ATTITUDE, params, gains, dt, 5)
        for _ in range(5):  # the ideal loop, RK4 at the same step
            f = lambda x_, v_: (v_, k1 * (ref - x_) - k2 * v_)  # noqa: E731
            a1, b1 = f(x, v)
            a2, b2 = f(x + dt / 2 * a1, v + dt / 2 * b1)
            a3, b3 = f(x + dt / 2 * a2, v + dt / 2 * b2)
            a4, b4 = f(x + dt * a3, v + dt * b3)
            x, v = x + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4), v + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        d = s[0, EULER] - x
        d[2] = wrap_angle(d[2])
        dev.append(d)
    return np.sqrt((np.array(dev) ** 2).mean(0))


def test_which_coupling_model_linearises_better() -> None:
    dev = {m: linearisation_deviation(m) for m in COUPLING_MODELS}
    # Roll and pitch: cancelling (24)'s couplings beats (23)'s; the exact inverse beats both.
    assert np.all(dev["nadour"][:2] < 0.5 * dev["bouabdallah"][:2])
    assert np.all(dev["exact"] < dev["nadour"]) and np.all(dev["exact"] < dev["bouabdallah"])
    assert dev["exact"].max() < 2e-3


# ---------------------------------------------------------------- robustness and the kernel


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 3), st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-1e3, 1e3))
def test_saturation_never_produces_nan(level: int, a: float, b: float, c: float) -> None:
    width = 7 if level == LEVEL_POSITION else 4
    cmd = np.resize(np.array([a, b, c, -b, a * 0.1, c, a + b]), (1, width))
    s = hover_state(np.array([[0.0, 0.0, 20.0]]), np.zeros(1), P)
    integ = np.zeros((1, 3))
    for _ in range(100):
        simulate(s, integ, cmd, level, P, G, DT, N_SUB)
    assert np.isfinite(s).all() and np.isfinite(integ).all()
    assert np.all((s[:, ROTORS] >= 0) & (s[:, ROTORS] <= P.w_max + 1e-9))


@pytest.mark.reference
@pytest.mark.parametrize("lag", [0.0, 0.0125])
@pytest.mark.parametrize("model", COUPLING_MODELS)
@pytest.mark.parametrize("level", [LEVEL_POSITION, LEVEL_VELOCITY, LEVEL_ATTITUDE, LEVEL_ROTOR])
def test_kernel_equals_numpy_reference(level: int, model: str, lag: float) -> None:
    rng = np.random.default_rng(level * 7 + len(model))
    params = dataclasses.replace(P, motor_time_constant=lag)
    gains = dataclasses.replace(G, coupling_model=model, ki=0.5)
    K = 6
    s = hover_state(rng.normal(size=(K, 3)), rng.uniform(-3, 3, K), params)
    s[:, VEL], s[:, RATES] = rng.normal(size=(K, 3)), rng.normal(size=(K, 3))
    s[:, EULER][:, :2] = rng.uniform(-0.5, 0.5, (K, 2))
    s[:, ROTORS] = rng.uniform(300, 600, (K, 4))
    cmd = {LEVEL_POSITION: rng.normal(size=(K, 7)), LEVEL_VELOCITY: rng.normal(size=(K, 4)),
           LEVEL_ATTITUDE: np.c_[rng.uniform(2, 15, K), rng.uniform(-0.7, 0.7, (K, 3))],
           LEVEL_ROTOR: rng.uniform(-50, 900, (K, 4))}[level]
    integ = rng.normal(scale=0.1, size=(K, 3))
    s2, integ2 = s.copy(), integ.copy()
    for _ in range(5):
        simulate(s, integ, cmd, level, params, gains, DT, N_SUB)
        reference.simulate(s2, integ2, cmd, level, params, gains, DT, N_SUB)
    np.testing.assert_allclose(s, s2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(integ, integ2, rtol=0, atol=1e-9)


@pytest.mark.reference
def test_parallel_path_equals_serial() -> None:
    K = PARALLEL_MIN_DRONES + 37
    rng = np.random.default_rng(9)
    s = hover_state(rng.normal(size=(K, 3)) * 5, rng.uniform(-3, 3, K), P)
    cmd = np.c_[rng.normal(size=(K, 3)) * 3, np.zeros((K, 3)), rng.uniform(-3, 3, K)]
    integ = np.zeros((K, 3))
    s2, integ2 = s.copy(), integ.copy()
    simulate(s, integ, cmd, LEVEL_POSITION, P, G, DT, N_SUB)
    advance_range(s2, integ2, cmd, LEVEL_POSITION, P.pack(), G.pack(), DT, N_SUB, 0, K)
    np.testing.assert_array_equal(s, s2)


def test_simulate_validates_its_arguments() -> None:
    s = hover_state(np.zeros((2, 3)), np.zeros(2), P)
    integ, cmd = np.zeros((2, 3)), np.zeros((2, 7))
    bad = s.copy()
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"state holds NaN.*drone 1"):
        simulate(bad, integ, cmd, LEVEL_POSITION, P, G, DT, N_SUB)
    cmd_bad = cmd.copy()
    cmd_bad[0, 6] = np.inf
    with pytest.raises(ValueError, match="command holds NaN"):
        simulate(s, integ, cmd_bad, LEVEL_POSITION, P, G, DT, N_SUB)
    with pytest.raises(ValueError, match="command must be"):
        simulate(s, integ, np.zeros((2, 4)), LEVEL_POSITION, P, G, DT, N_SUB)
    with pytest.raises(ValueError, match="dt"):
        simulate(s, integ, cmd, LEVEL_POSITION, P, G, 0.0, N_SUB)
    with pytest.raises(ValueError, match="n_substeps"):
        simulate(s, integ, cmd, LEVEL_POSITION, P, G, DT, 0)
    with pytest.raises(ValueError, match="level"):
        simulate(s, integ, cmd, 7, P, G, DT, N_SUB)
    with pytest.raises(ValueError, match="C-contiguous"):
        simulate(np.asfortranarray(s), integ, cmd, LEVEL_POSITION, P, G, DT, N_SUB)
    with pytest.raises(ValueError, match="params"):
        simulate(s, integ, cmd, LEVEL_POSITION, np.zeros(3), G, DT, N_SUB)


def test_gains_from_bandwidth_and_validation() -> None:
    g = CascadeGains.from_bandwidth(xy_wn=2.0, xy_zeta=0.8, att_wn=12.0, coupling_model="bouabdallah")
    assert (g.xy_k1, g.xy_k2, g.att_k1) == pytest.approx((4.0, 3.2, 144.0))
    assert dataclasses.asdict(CascadeGains.from_bandwidth()) == dataclasses.asdict(CascadeGains())
    with pytest.raises(ValueError, match="att_k1"):
        CascadeGains.from_bandwidth(xy_wn=5.0, att_wn=4.0)
    with pytest.raises(ValueError, match="coupling_model"):
        CascadeGains(coupling_model="quaternion")
    with pytest.raises(ValueError, match="max_tilt"):
        CascadeGains(max_tilt=1.6)
    with pytest.raises(ValueError, match="xy_wn"):
        CascadeGains.from_bandwidth(xy_wn=float("nan"))
