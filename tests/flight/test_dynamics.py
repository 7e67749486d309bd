"""Tests of the quadrotor model (eqs. 18-20) and the appendix models (eqs. 23-24, 42)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from climb_env.config.presets import load_quadrotor_params
from climb_env.flight.cascade import LEVEL_ROTOR, CascadeGains, simulate
from climb_env.flight.dynamics import (
    EULER, POS, RATES, ROTORS, STATE_DIM, VEL, QuadrotorParams, appendix_validation_errors,
    approx_euler_accel, body_accel_from_euler, body_rates_from_euler, euler_rates_from_body,
    hover_state, inverse_dynamics_torque, rk4_step, rotation_matrix,
    rotor_wrench, state_derivative, substeps_per_control,
)

P = QuadrotorParams()
angles = st.floats(-1.2, 1.2)


def random_state(rng: np.random.Generator, K: int, params: QuadrotorParams = P) -> np.ndarray:
    s = hover_state(rng.normal(size=(K, 3)), rng.uniform(-3, 3, K), params)
    s[:, VEL] = rng.normal(size=(K, 3))
    s[:, EULER][:, :2] = rng.uniform(-0.6, 0.6, (K, 2))
    s[:, RATES] = rng.normal(size=(K, 3))
    s[:, ROTORS] = rng.uniform(200, 700, (K, 4))
    return s


def run(state: np.ndarray, cmd: np.ndarray, params: QuadrotorParams, dt: float, n: int) -> np.ndarray:
    for _ in range(n):
        state = rk4_step(state, cmd, params, dt)
    return state


# ---------------------------------------------------------------- kinematics and frames


@settings(max_examples=40, deadline=None)
@given(angles, angles, st.floats(-3.1, 3.1))
def test_rotation_matrix_is_zyx_like_scipy(phi: float, theta: float, psi: float) -> None:
    R = rotation_matrix(np.array([phi, theta, psi]))
    ref = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()  # intrinsic z-y'-x'' = eul2rotm
    np.testing.assert_allclose(R, ref, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(angles, angles, st.floats(-3.1, 3.1), st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
def test_euler_rate_kinematics_match_rotation_derivative(phi, theta, psi, dphi, dth, dpsi) -> None:
    """[w]x = R^T R' (eq. 42) by central differences agrees with the exact W(eps) eps'."""
    eul, de = np.array([phi, theta, psi]), np.array([dphi, dth, dpsi])
    h = 1e-6
    dR = (rotation_matrix(eul + h * de) - rotation_matrix(eul - h * de)) / (2 * h)
    skew = rotation_matrix(eul).T @ dR
    w_fd = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    w = body_rates_from_euler(eul, de)
    np.testing.assert_allclose(w, w_fd, atol=1e-7)
    np.testing.assert_allclose(euler_rates_from_body(eul, w), de, atol=1e-10)


def test_body_accel_is_derivative_of_body_rates() -> None:
    rng = np.random.default_rng(1)
    e0, de, dde = rng.uniform(-1, 1, 3), rng.normal(size=3), rng.normal(size=3)
    h = 1e-5

    def w_at(t: float) -> np.ndarray:
        return body_rates_from_euler(e0 + de * t + 0.5 * dde * t * t, de + dde * t)

    fd = (w_at(h) - w_at(-h)) / (2 * h)
    np.testing.assert_allclose(body_accel_from_euler(e0, de, dde), fd, atol=1e-8)


# ---------------------------------------------------------------- equilibria and invariants


def test_hover_is_an_exact_equilibrium_for_60_s() -> None:
    s0 = hover_state(np.array([[1.0, -2.0, 20.0], [0, 0, 5]]), np.array([0.3, -2.0]), P)
    cmd = np.full((2, 4), P.hover_rotor_speed)
    s = run(s0.copy(), cmd, P, 0.002, 30000)
    np.testing.assert_allclose(s, s0, atol=1e-9)
    # The numba kernel at rotor level, too.
    s = s0.copy()
    simulate(s, np.zeros((2, 3)), cmd, LEVEL_ROTOR, P, CascadeGains(), 0.002, 30000)
    np.testing.assert_allclose(s, s0, atol=1e-9)


def test_free_fall_follows_the_parabola_at_any_attitude() -> None:
    rng = np.random.default_rng(2)
    s0 = random_state(rng, 4)
    s0[:, ROTORS] = 0.0
    cmd = np.zeros((4, 4))
    T, dt = 2.0, 0.005
    s = run(s0.copy(), cmd, P, dt, int(T / dt))
    expect = s0[:, POS] + s0[:, VEL] * T
    expect[:, 2] -= 0.5 * P.g * T * T
    np.testing.assert_allclose(s[:, POS], expect, atol=1e-9)
    np.testing.assert_allclose(s[:, 5], s0[:, 5] - P.g * T, atol=1e-9)


def angular_momentum_world(s: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """R (I w + h) with the rotors' momentum h = -Ir w_g e3 (spin convention of dynamics.py)."""
    inertia = np.array([params.Ixx, params.Iyy, params.Izz])
    w_g = s[:, 12] - s[:, 13] + s[:, 14] - s[:, 15]
    body = inertia * s[:, RATES]
    body[:, 2] -= params.Ir * w_g
    return np.einsum("kij,kj->ki", rotation_matrix(s[:, EULER]), body)


@pytest.mark.parametrize("spinning", [False, True])
def test_torque_free_rotation_conserves_momentum_and_energy(spinning: bool) -> None:
    """No rotor torque: total angular momentum (body + rotors) is constant in the world frame,
    and so is the body's kinetic energy. With spinning rotors (w1 = w3 != w2 = w4, kd = 0, a
    large Ir) this checks the gyroscopic torque's sign against the spin convention."""
    params = dataclasses.replace(P, kd=0.0, Ir=2e-4 if spinning else P.Ir, motor_time_constant=0.0)
    rng = np.random.default_rng(3)
    s0 = random_state(rng, 3, params)
    s0[:, RATES] = rng.normal(scale=3.0, size=(3, 3))
    cmd = np.tile([500.0, 300.0, 500.0, 300.0] if spinning else [0.0] * 4, (3, 1))
    s0[:, ROTORS] = cmd

    def drift(dt: float) -> tuple[float, float]:
        s = run(s0.copy(), cmd, params, dt, int(round(2.0 / dt)))
        L0, L = angular_momentum_world(s0, params), angular_momentum_world(s, params)
        inertia = np.array([params.Ixx, params.Iyy, params.Izz])
        e0 = (inertia * s0[:, RATES] ** 2).sum(1)
        e = (inertia * s[:, RATES] ** 2).sum(1)
        return float(np.abs(L - L0).max() / np.abs(L0).max()), float(np.abs(e / e0 - 1).max())

    dL, dE = drift(0.002)
    assert dL < 1e-8 and dE < 1e-8
    # RK4's error, not a conservation law of the scheme: it shrinks ~16x per halved step.
    dL2, _ = drift(0.004)
    assert dL2 > 5 * dL


def test_rk4_agrees_with_solve_ivp() -> None:
    rng = np.random.default_rng(4)
    s0 = random_state(rng, 3)
    cmd = P.hover_rotor_speed * rng.uniform(0.95, 1.05, (3, 4))  # tumbling, clear of gimbal lock
    T, dt = 1.0, 0.001

    def f(_t: float, y: np.ndarray) -> np.ndarray:
        return state_derivative(y.reshape(3, STATE_DIM), cmd, P).ravel()

    ref = solve_ivp(f, (0, T), s0.ravel(), method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    s = run(s0.copy(), cmd, P, dt, int(T / dt))
    assert np.abs(s[:, 7]).max() < 1.3  # theta: away from the ZYX singularity
    np.testing.assert_allclose(s.ravel(), ref, rtol=0, atol=1e-8 * (1 + np.abs(ref)).max())


def test_rotor_saturation_and_lag() -> None:
    s = hover_state(np.zeros((1, 3)), np.zeros(1), P)
    s = run(s, np.array([[5000.0, -10.0, 838.0, 600.0]]), P, 0.001, 200)  # 16 time constants
    np.testing.assert_allclose(s[0, ROTORS], [P.w_max, 0.0, P.w_max, 600.0], atol=1e-3)
    w = hover_state(np.zeros((1, 3)), np.zeros(1), P)
    w = run(w, np.full((1, 4), 600.0), P, 0.0005, int(round(P.motor_time_constant / 0.0005)))
    frac = (w[0, 12] - P.hover_rotor_speed) / (600.0 - P.hover_rotor_speed)
    assert frac == pytest.approx(1 - np.exp(-1), abs=1e-6)  # one time constant of a first-order lag


def test_rotor_wrench_conventions() -> None:
    u1, tau = rotor_wrench(np.array([[0.0, 100.0, 0.0, 0.0], [100.0, 0.0, 0.0, 0.0]]), P)
    f = P.kl * 1e4
    np.testing.assert_allclose(u1, [f, f])
    np.testing.assert_allclose(tau[0], [P.arm * f, 0, -P.kd * 1e4])  # rotor 2 at +y, ccw
    np.testing.assert_allclose(tau[1], [0, -P.arm * f, P.kd * 1e4])  # rotor 1 at +x, cw


# ---------------------------------------------------------------- appendix (§6)


def test_models_23_and_24_at_t_half() -> None:
    e = appendix_validation_errors(np.array([0.5]), P)
    for name in ("phi", "theta", "psi"):
        assert e[f"E_{name}_c"][0] < 1e-20
        assert e[f"E_{name}_b"][0] == pytest.approx((15 * 15) ** 2, rel=1e-12)


def test_model_24_far_better_near_t_half_but_not_everywhere() -> None:
    near = appendix_validation_errors(0.5 + np.linspace(-1e-3, 1e-3, 201), P)
    for name in ("phi", "theta", "psi"):
        assert np.all(near[f"E_{name}_c"] <= 0.01 * near[f"E_{name}_b"])
    # 5 ms away the angles (0.064 rad) are no longer small and (24) is the worse model.
    far = appendix_validation_errors(np.array([0.495, 0.505]), P)
    assert np.all(far["E_phi_c"] > far["E_phi_b"])


@settings(max_examples=30, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-800, 800))
def test_model_24_exact_at_level_attitude(dphi: float, dth: float, dpsi: float, w_g: float) -> None:
    """At phi = theta = 0, eq. 24 equals the exact dynamics for any yaw, rates and torque."""
    rng = np.random.default_rng(int(abs(dphi) * 1e6) % 2**32)
    rates, acc = np.array([dphi, dth, dpsi]), rng.normal(size=3)
    eul = np.array([0.0, 0.0, rng.uniform(-3, 3)])
    tau = inverse_dynamics_torque(eul, rates, acc, P, w_g)
    np.testing.assert_allclose(approx_euler_accel("nadour", rates, tau, P, w_g), acc, atol=1e-9)
    b = approx_euler_accel("bouabdallah", rates, tau, P, w_g)
    np.testing.assert_allclose(acc - b, [dth * dpsi, -dphi * dpsi, dphi * dth], atol=1e-9)


def test_inverse_dynamics_drives_the_full_model() -> None:
    """tau from eq. 42 fed to eq. 19 gives back the requested Euler accelerations."""
    rng = np.random.default_rng(5)
    eul, de, dde = rng.uniform(-0.8, 0.8, 3), rng.normal(size=3), rng.normal(size=3)
    tau = inverse_dynamics_torque(eul, de, dde, P, 0.0)
    s = hover_state(np.zeros((1, 3)), np.zeros(1), P)
    s[0, EULER], s[0, RATES] = eul, body_rates_from_euler(eul, de)
    s[0, ROTORS] = 0.0
    d = state_derivative(s, np.zeros((1, 4)), dataclasses.replace(P, motor_time_constant=0.0))
    dw = d[0, RATES] + tau / np.array([P.Ixx, P.Iyy, P.Izz])  # add the torque the rotors lack
    np.testing.assert_allclose(dw, body_accel_from_euler(eul, de, dde), atol=1e-9)


def test_approx_model_name_is_validated() -> None:
    with pytest.raises(ValueError, match="model"):
        approx_euler_accel("euler", np.zeros(3), np.zeros(3), P)


# ---------------------------------------------------------------- parameters and validation


def test_presets_load_and_default_is_the_hummingbird() -> None:
    assert dataclasses.asdict(load_quadrotor_params("hummingbird")) == dataclasses.asdict(QuadrotorParams())
    iris = load_quadrotor_params("iris")
    assert iris.mass == 1.5 and iris.hover_rotor_speed < iris.w_max


@pytest.mark.parametrize(
    "field, value",
    [("mass", -1.0), ("Ixx", 0.0), ("kl", float("nan")), ("w_max", 100.0), ("Izz", 1.0), ("g", float("inf"))],
)
def test_params_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(P, **{field: value})


def test_unknown_preset_and_yaml_keys(tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match="name_or_path"):
        load_quadrotor_params("no_such_drone")
    bad = tmp_path / "bad.yaml"
    bad.write_text("mass: 1.0\nthrust_coeff: 2.0\n")
    with pytest.raises(ValueError, match="thrust_coeff"):
        load_quadrotor_params(bad)


def test_substeps_per_control() -> None:
    assert substeps_per_control(0.02, 0.002) == 10
    assert substeps_per_control(0.02, 0.001) == 20
    with pytest.raises(ValueError, match="physics_dt"):
        substeps_per_control(0.02, 0.003)
    with pytest.raises(ValueError, match="control_dt"):
        substeps_per_control(-0.02, 0.002)


def test_hover_state_validates() -> None:
    with pytest.raises(ValueError, match="positions"):
        hover_state(np.zeros((2, 2)), np.zeros(2), P)
    with pytest.raises(ValueError, match="yaws"):
        hover_state(np.zeros((2, 3)), np.zeros(3), P)


def test_appendix_script_writes_the_figure(tmp_path, capsys) -> None:  # noqa: ANN001
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "appendix_fig14.py"
    spec = importlib.util.spec_from_file_location("appendix_fig14", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "fig14.png"
    module.main(["--out", str(out), "--preset", "iris"])
    assert out.stat().st_size > 10_000
    assert "E_phi_b: at t=0.5 50625" in capsys.readouterr().out
