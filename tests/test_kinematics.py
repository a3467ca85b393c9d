"""Tests of the paper's kinematics (eqs. 1-12); no MuJoCo needed."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zoe_env import kinematics as kin
from zoe_env.geometry import ZOE, RoverGeometry

pytestmark = pytest.mark.core  # no MuJoCo, no SB3: make test-core

DEG = math.pi / 180.0
H = ZOE.joint_to_contact
L = ZOE.length
B = ZOE.axle_width


def angles(limit_deg: float) -> st.SearchStrategy[float]:
    return st.floats(-limit_deg * DEG, limit_deg * DEG, allow_nan=False)


# --- eqs. (4)-(7) ------------------------------------------------------------


def test_contact_points_flat_nominal():
    p = kin.wheel_contact_points(0.0, 0.0, 0.0, 0.0, 0.0)
    expected = np.array([[-B / 2, L / 2, -H], [B / 2, L / 2, -H], [-B / 2, -L / 2, -H], [B / 2, -L / 2, -H]])
    np.testing.assert_allclose(p, expected, atol=1e-15)


def test_contact_points_match_homogeneous_transform_product():
    """The closed-form points equal the product of eqs. (4)-(7) written as 4x4 matrices."""
    rng = np.random.default_rng(1)

    def trans(x, y, z):
        t = np.eye(4)
        t[:3, 3] = (x, y, z)
        return t

    def rot(axis, a):
        c, s = math.cos(a), math.sin(a)
        r = np.eye(4)
        i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        return r

    for _ in range(50):
        tf, tr, phi, g, b, a = rng.uniform(-0.6, 0.6, 6)
        x, y, z = rng.uniform(-5, 5, 3)
        world = trans(x, y, z) @ rot("z", a) @ rot("x", b) @ rot("y", g)
        rows = []
        for theta, roll, jy in ((tf, phi, L / 2), (tr, -phi, -L / 2)):
            axle = trans(0, jy, 0) @ rot("y", roll) @ rot("z", theta)
            for sx in (-B / 2, B / 2):
                rows.append((world @ axle @ np.array([sx, 0.0, -H, 1.0]))[:3])
        got = kin.wheel_contact_points(tf, tr, phi, g, b, a, x, y, z)
        np.testing.assert_allclose(got, np.array(rows), atol=1e-12)


def test_contact_points_eq6_explicit_matrix():
    """Eq. (6)'s printed matrix equals Trans · Rot_y(φ) · Rot_z(θ) (checked through one wheel)."""
    theta, phi = 0.3, -0.2
    cp, sp, ct, s_t = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    m = np.array(
        [[cp * ct, -cp * s_t, sp, 0], [s_t, ct, 0, L / 2], [-sp * ct, sp * s_t, cp, 0], [0, 0, 0, 1]]
    )
    fr = m @ np.array([B / 2, 0, -H, 1.0])
    np.testing.assert_allclose(kin.wheel_contact_points(theta, 0.0, phi, 0.0, 0.0)[1], fr[:3], atol=1e-15)


def test_contact_points_broadcast():
    thetas = np.linspace(-0.3, 0.3, 7)
    batch = kin.wheel_contact_points(thetas, -thetas, 0.1, 0.05, -0.02)
    assert batch.shape == (7, 4, 3)
    for i, t in enumerate(thetas):
        np.testing.assert_allclose(batch[i], kin.wheel_contact_points(t, -t, 0.1, 0.05, -0.02), atol=1e-15)


def test_forward_axis_projects_on_plus_y_when_yaw_zero():
    """With α = 0 the body's forward axis projects onto world +y whatever β and γ (eq. 7 order)."""
    for g, b in [(0.3, 0.2), (-0.4, 0.1), (0.2, -0.5)]:
        fwd = kin.body_rotation(g, b) @ np.array([0.0, 1.0, 0.0])
        assert abs(fwd[0]) < 1e-15 and fwd[1] > 0


def test_body_angles_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(100):
        g, b, a = rng.uniform(-1.2, 1.2, 3)
        got = kin.body_angles_from_matrix(kin.body_rotation(g, b, a))
        np.testing.assert_allclose(got, (g, b, a), atol=1e-12)


# --- eqs. (1)-(3) ------------------------------------------------------------


def test_nominal_steer_angle():
    assert kin.nominal_steer_angle(math.inf) == 0.0
    assert kin.nominal_steer_angle(-math.inf) == 0.0
    assert kin.nominal_steer_angle(5.0) == pytest.approx(math.atan(L / 10.0), abs=1e-15)
    assert kin.nominal_steer_angle(-5.0) == pytest.approx(-math.atan(L / 10.0), abs=1e-15)
    # the CMU page's 2.5 m turning radius at the body centre needs 20.9°
    assert math.degrees(kin.nominal_steer_angle(2.5)) == pytest.approx(20.9, abs=0.05)


@pytest.mark.parametrize("radius", [3.0, -3.0, 5.0, -5.0, 10.0, -10.0, 2.5])
@pytest.mark.parametrize("speed", [0.5, -0.3])
def test_2d_law_is_omega_times_distance_to_icr(radius, speed):
    """At the nominal angles each wheel's speed is ω × its lever arm about the ICR."""
    theta = kin.nominal_steer_angle(radius)
    v = kin.wheel_velocities_2d(speed, radius, theta, -theta)
    omega = speed / radius
    icr = np.array([-radius, 0.0])
    points = kin.wheel_contact_points(theta, -theta, 0.0, 0.0, 0.0)
    for i, steer in enumerate((theta, theta, -theta, -theta)):
        rel = points[i, :2] - icr
        velocity = omega * np.array([-rel[1], rel[0]])  # ω ẑ × r
        rolling_dir = np.array([-math.sin(steer), math.cos(steer)])
        assert abs(float(velocity @ (np.array([math.cos(steer), math.sin(steer)])))) < 1e-12  # no side-slip
        assert v[i] == pytest.approx(float(velocity @ rolling_dir), abs=1e-12)


def test_2d_law_straight_is_uniform():
    np.testing.assert_allclose(kin.wheel_velocities_2d(0.5, math.inf, 0.0, 0.0), [0.5] * 4, atol=0)


def test_feedback_sign_makes_steer_error_decay():
    """Integrate θ̇ = (v_r - v_l)/B - ω_body per axle: the error decays with τ = B / (2 Kp)."""
    radius, speed = 5.0, 0.5
    theta_nom = kin.nominal_steer_angle(radius)
    omega_body = speed / radius
    tf, tr = theta_nom + 0.2, -theta_nom - 0.15
    dt = 1e-3
    errors = [(abs(tf - theta_nom), abs(tr + theta_nom))]
    for _ in range(2000):
        v = kin.wheel_velocities_2d(speed, radius, tf, tr)
        tf += ((v[1] - v[0]) / B - omega_body) * dt
        tr += ((v[3] - v[2]) / B - omega_body) * dt
        errors.append((abs(tf - theta_nom), abs(tr + theta_nom)))
    e = np.array(errors)
    assert np.all(np.diff(e, axis=0) <= 0)
    tau = B / (2 * ZOE.kp)
    np.testing.assert_allclose(e[-1], e[0] * math.exp(-2.0 / tau), rtol=0.01)


def test_kp_override_and_rear_target():
    v = kin.wheel_velocities_2d(0.0, math.inf, 0.1, 0.0, kp=3.0)
    np.testing.assert_allclose(v, [0.3, -0.3, 0.0, 0.0], atol=1e-15)
    v = kin.wheel_velocities_2d(0.0, 5.0, 0.0, 0.0)
    theta = kin.nominal_steer_angle(5.0)
    # front must turn CCW (+θ̃): right wheel faster; rear must turn CW (-θ̃): left wheel faster
    assert v[1] > v[0] and v[2] > v[3]
    assert v[1] - v[0] == pytest.approx(2 * ZOE.kp * theta)


def test_3d_law_reduces_to_2d_law():
    rng = np.random.default_rng(3)
    for _ in range(20):
        speed, tf, tr = rng.uniform(-1, 1), rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4)
        radius = float(rng.choice([3.0, -7.0, math.inf]))
        theta = kin.nominal_steer_angle(radius)
        v3 = kin.wheel_velocities_3d(speed, radius, tf, tr, theta, -theta, np.ones(4))
        np.testing.assert_allclose(v3, kin.wheel_velocities_2d(speed, radius, tf, tr), atol=1e-15)


def test_3d_law_scales_feedforward_only():
    s = np.array([1.2, 1.0, 1.5, 1.1])
    v = kin.wheel_velocities_3d(0.5, math.inf, 0.05, -0.02, 0.1, 0.03, s)
    fb_f, fb_r = ZOE.kp * (0.1 - 0.05), ZOE.kp * (0.03 + 0.02)
    np.testing.assert_allclose(
        v, [0.5 * 1.2 - fb_f, 0.5 + fb_f, 0.5 * 1.5 - fb_r, 0.5 * 1.1 + fb_r], atol=1e-15
    )


# --- Algorithm 1 ---------------------------------------------------------------


@pytest.mark.parametrize("theta_deg", [0.0, 5.0, -12.0, 21.0])
def test_algorithm1_flat_is_exact(theta_deg):
    theta = theta_deg * DEG
    sol = kin.compensated_steer_angles(theta, 0.0, 0.0, 0.0)
    assert sol.front == theta and sol.rear == -theta
    assert sol.alpha_minus_psi == 0.0 and sol.iterations == 0


@pytest.mark.parametrize("theta_deg", [3.0, -15.0, 21.0])
@pytest.mark.parametrize("gamma_deg", [4.0, -10.0])
def test_algorithm1_pure_body_roll(theta_deg, gamma_deg):
    theta, gamma = theta_deg * DEG, gamma_deg * DEG
    sol = kin.compensated_steer_angles(theta, 0.0, gamma, 0.0)
    expected = math.atan(math.cos(gamma) * math.tan(theta))
    assert sol.front == pytest.approx(expected, abs=1e-10)
    assert sol.rear == pytest.approx(-expected, abs=1e-10)
    assert sol.alpha_minus_psi == pytest.approx(0.0, abs=1e-10)


@pytest.mark.parametrize("theta_deg", [3.0, -15.0, 21.0])
@pytest.mark.parametrize("beta_deg", [6.0, -10.0])
def test_algorithm1_pure_body_pitch(theta_deg, beta_deg):
    theta, beta = theta_deg * DEG, beta_deg * DEG
    sol = kin.compensated_steer_angles(theta, 0.0, 0.0, beta)
    expected = math.atan(math.tan(theta) / math.cos(beta))
    assert sol.front == pytest.approx(expected, abs=1e-10)
    assert sol.rear == pytest.approx(-expected, abs=1e-10)
    assert sol.alpha_minus_psi == pytest.approx(0.0, abs=1e-10)


@pytest.mark.parametrize("phi_deg", [10.0, -7.0, 15.0])
def test_algorithm1_pure_axle_roll(phi_deg):
    phi = phi_deg * DEG
    sol = kin.compensated_steer_angles(0.0, phi, 0.0, 0.0)
    expected = math.atan(H * math.sin(2 * phi) / L)
    assert sol.front == pytest.approx(expected, abs=1e-10)
    assert sol.rear == pytest.approx(expected, abs=1e-10)  # same sign: both axles steer the same way
    assert sol.alpha_minus_psi == pytest.approx(-math.atan(2 * H * math.sin(phi) / L), abs=1e-10)


def test_algorithm1_axle_roll_10deg_needs_455():
    sol = kin.compensated_steer_angles(0.0, 10 * DEG, 0.0, 0.0)
    assert math.degrees(sol.front) == pytest.approx(4.55, abs=0.005)


@pytest.mark.parametrize(("gamma_deg", "beta_deg"), [(8.0, 6.0), (-10.0, 4.0), (5.0, -9.0)])
def test_algorithm1_roll_and_pitch(gamma_deg, beta_deg):
    gamma, beta = gamma_deg * DEG, beta_deg * DEG
    sol = kin.compensated_steer_angles(0.0, 0.0, gamma, beta)
    expected = math.atan(-math.tan(beta) * math.sin(gamma))
    assert sol.front == pytest.approx(expected, abs=1e-10)
    assert sol.rear == pytest.approx(expected, abs=1e-10)
    assert sol.alpha_minus_psi == pytest.approx(0.0, abs=1e-10)


def test_algorithm1_paper_ramp_pose():
    """CONTROLLER.md §9: FL on the ramp top needs θ̃comp = [+2.56°, +4.13°], α-ψ = -4.11°."""
    sol = kin.compensated_steer_angles(0.0, 7.28 * DEG, 7.28 * DEG, 5.73 * DEG)
    assert math.degrees(sol.front) == pytest.approx(2.56, abs=0.005)
    assert math.degrees(sol.rear) == pytest.approx(4.13, abs=0.005)
    assert math.degrees(sol.alpha_minus_psi) == pytest.approx(-4.11, abs=0.005)


def test_alpha_minus_psi_aligns_rear_to_front_vectors():
    """A7: on a side-symmetric pose Rot_z(α-ψ) turns both rear→front vectors onto +y."""
    for phi in (0.1, -0.2):
        p = kin.wheel_contact_points(0.0, 0.0, phi, 0.0, 0.0)
        amp = kin.alpha_minus_psi(p)
        rotated = kin.wheel_contact_points(0.0, 0.0, phi, 0.0, 0.0, alpha=amp)
        for front, rear in ((0, 2), (1, 3)):
            d = rotated[front] - rotated[rear]
            assert abs(d[0]) < 1e-12 and d[1] > 0


@settings(max_examples=400, deadline=None)
@given(theta=angles(21.0), phi=angles(15.0), gamma=angles(10.0), beta=angles(10.0))
def test_algorithm1_converges_within_4_iterations(theta, phi, gamma, beta):
    sol = kin.compensated_steer_angles(theta, phi, gamma, beta)
    assert sol.iterations <= 4
    assert sol.residual < 1e-10
    # the returned angles solve eqs. (10)-(11): axles at their nominal heading angles
    p = kin.wheel_contact_points(sol.front, sol.rear, phi, gamma, beta, alpha=sol.alpha_minus_psi)
    psi_f = math.atan2(p[1, 1] - p[0, 1], p[1, 0] - p[0, 0])
    psi_r = math.atan2(p[3, 1] - p[2, 1], p[3, 0] - p[2, 0])
    assert psi_f == pytest.approx(theta, abs=1e-9)
    assert psi_r == pytest.approx(-theta, abs=1e-9)


def test_algorithm1_fixed_alpha_minus_psi_variant():
    free = kin.compensated_steer_angles(0.1, 0.12, 0.05, 0.04)
    fixed = kin.compensated_steer_angles(0.1, 0.12, 0.05, 0.04, alpha_minus_psi=free.alpha_minus_psi)
    assert fixed.front == pytest.approx(free.front, abs=1e-9)
    held = kin.compensated_steer_angles(0.1, 0.12, 0.05, 0.04, alpha_minus_psi=0.0)
    assert held.alpha_minus_psi == 0.0 and abs(held.front - free.front) > 1e-3


def test_algorithm1_reports_non_convergence():
    with pytest.raises(kin.ConvergenceError, match="did not converge") as info:
        kin.compensated_steer_angles(0.3, 0.2, 0.1, 0.1, max_iter=1)
    assert info.value.last.iterations == 1 and info.value.last.residual >= 1e-10


# --- Algorithm 2 and eq. (12) --------------------------------------------------


def test_slope_scale_values_and_cap():
    rw, dt, omega = ZOE.wheel_radius, 0.05, 0.15 / ZOE.wheel_radius
    dist = rw * omega * dt
    slope, s = kin.slope_scale(dist * math.sin(36 * DEG), omega, dt)
    assert slope == pytest.approx(36 * DEG, abs=1e-12)
    assert s == pytest.approx(1.236, abs=5e-4)
    # reverse driving and descending give the same scale
    assert kin.slope_scale(-dist * math.sin(36 * DEG), -omega, dt)[1] == pytest.approx(s)
    # the cap: slopes above acos(1/1.5) = 48.2° give exactly 1.5, including the asin clip
    for frac in (math.sin(50 * DEG), 1.0, 3.0, -5.0):
        assert kin.slope_scale(dist * frac, omega, dt)[1] == ZOE.s_comp_cap
    assert kin.slope_scale(dist * 3.0, omega, dt)[0] == pytest.approx(math.pi / 2)
    # a wheel that hardly rolled
    assert kin.slope_scale(0.1, 0.0, dt) == (0.0, 1.0)
    assert kin.slope_scale(0.1, 1e-12, dt) == (0.0, 1.0)


def test_slope_scale_custom_cap():
    geo = RoverGeometry(s_comp_cap=1.1)
    assert kin.slope_scale(0.01, 1.0, 0.05, geometry=geo)[1] == 1.1


def test_feedforward_scaler_on_constant_slope():
    """Climbing a 20° slope: the body rises while its pose stays constant."""
    dt, omega = 0.05, 1.5
    rise = ZOE.wheel_radius * omega * dt * math.sin(20 * DEG)
    scaler = kin.FeedforwardScaler()
    pose = (0.0, 0.0, 0.0, 0.0, 20 * DEG)
    np.testing.assert_array_equal(scaler.update(*pose, rise, [omega] * 4, dt), np.ones(4))
    s = scaler.update(*pose, rise, [omega] * 4, dt)
    np.testing.assert_allclose(s, [1 / math.cos(20 * DEG)] * 4, atol=1e-12)
    np.testing.assert_allclose(scaler.slopes, [20 * DEG] * 4, atol=1e-12)
    scaler.reset()
    np.testing.assert_array_equal(scaler.update(*pose, rise, [omega] * 4, dt), np.ones(4))


def test_feedforward_scaler_uses_pose_change():
    """A front-roll change raises one side's wheel points: only those see a slope (A13)."""
    scaler = kin.FeedforwardScaler()
    scaler.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [1.0] * 4, 0.05)
    s = scaler.update(0.0, 0.0, 0.02, 0.0, 0.0, 0.0, [1.0] * 4, 0.05)
    z0 = kin.wheel_contact_points(0, 0, 0, 0, 0)[:, 2]
    z1 = kin.wheel_contact_points(0, 0, 0.02, 0, 0)[:, 2]
    for i in range(4):
        expected = kin.slope_scale(z1[i] - z0[i], 1.0, 0.05)[1]
        assert s[i] == pytest.approx(expected, abs=1e-12)
    assert s[0] > 1.0 and s[3] > 1.0  # FL rises, RR rises (rear roll = -front)


def test_feedforward_scaler_smoothing():
    dt, omega = 0.05, 1.0
    rise = ZOE.wheel_radius * omega * dt * math.sin(30 * DEG)
    raw, smooth = kin.FeedforwardScaler(), kin.FeedforwardScaler(slope_smoothing=0.5)
    for sc in (raw, smooth):
        sc.update(0, 0, 0, 0, 0, 0.0, [omega] * 4, dt)
        sc.update(0, 0, 0, 0, 0, rise, [omega] * 4, dt)
    np.testing.assert_allclose(smooth.slopes, 0.5 * raw.slopes, atol=1e-12)
    with pytest.raises(ValueError, match="slope_smoothing"):
        kin.FeedforwardScaler(slope_smoothing=1.0)


def test_wheel_slip_signs():
    omega = 1.0
    rim = ZOE.wheel_radius * omega
    assert kin.wheel_slip(rim, omega) == pytest.approx(0.0, abs=1e-12)
    assert kin.wheel_slip(0.9 * rim, omega) == pytest.approx(10.0)  # spinning (climb): positive
    assert kin.wheel_slip(1.17 * rim, omega) == pytest.approx(-17.0)  # sliding (descent): negative
    assert kin.wheel_slip(-0.9 * rim, -omega) == pytest.approx(10.0)  # reverse: same meaning
    with pytest.raises(ValueError, match="stopped wheel"):
        kin.wheel_slip(0.1, 0.0)


# --- bad input -----------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_scalars_raise_naming_the_argument(bad):
    with pytest.raises(ValueError, match="phi_front"):
        kin.compensated_steer_angles(0.0, bad, 0.0, 0.0)
    with pytest.raises(ValueError, match="theta_rear"):
        kin.wheel_velocities_2d(0.5, 5.0, 0.0, bad)
    with pytest.raises(ValueError, match="speed"):
        kin.wheel_velocities_3d(bad, 5.0, 0.0, 0.0, 0.0, 0.0, np.ones(4))
    with pytest.raises(ValueError, match="dh_wheel"):
        kin.slope_scale(bad, 1.0, 0.05)
    with pytest.raises(ValueError, match="gamma"):
        kin.wheel_contact_points(0.0, 0.0, 0.0, bad, 0.0)
    with pytest.raises(ValueError, match="dh_robot"):
        kin.FeedforwardScaler().update(0, 0, 0, 0, 0, bad, np.ones(4), 0.05)


def test_bad_shapes_raise_naming_the_argument():
    with pytest.raises(ValueError, match=r"s_comp must have shape \(4,\)"):
        kin.wheel_velocities_3d(0.5, 5.0, 0.0, 0.0, 0.0, 0.0, np.ones(3))
    with pytest.raises(ValueError, match="s_comp must be finite"):
        kin.wheel_velocities_3d(0.5, 5.0, 0.0, 0.0, 0.0, 0.0, [1, 1, math.nan, 1])
    with pytest.raises(ValueError, match="omega_enc must have shape"):
        kin.FeedforwardScaler().update(0, 0, 0, 0, 0, 0.0, np.ones((2, 2)), 0.05)
    with pytest.raises(ValueError, match="theta_nominal must be a scalar"):
        kin.compensated_steer_angles(np.zeros(2), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="speed must be a real number"):
        kin.wheel_velocities_2d("fast", 5.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="must broadcast"):
        kin.wheel_contact_points(np.zeros(3), np.zeros(2), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="points must be"):
        kin.alpha_minus_psi(np.zeros((3, 3)))


def test_bad_radius_and_dt():
    for bad in (0.0, math.nan):
        with pytest.raises(ValueError, match="turn_radius"):
            kin.nominal_steer_angle(bad)
    with pytest.raises(ValueError, match="dt must be > 0"):
        kin.slope_scale(0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="tol"):
        kin.compensated_steer_angles(0.0, 0.0, 0.0, 0.0, tol=0.0)


def test_geometry_validation():
    with pytest.raises(ValueError, match="wheel_radius"):
        RoverGeometry(wheel_radius=-1.0)
    with pytest.raises(ValueError, match="s_comp_cap"):
        RoverGeometry(s_comp_cap=0.9)
    assert ZOE.joint_to_contact == pytest.approx(0.444)


def test_kinematics_does_not_import_mujoco():
    code = "import sys, zoe_env.kinematics, zoe_env.geometry; sys.exit('mujoco' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_a_point_into_a_frame_and_out_again_is_itself_and_the_frame_turns_as_its_yaw():
    frame = (2.0, -1.0, math.pi / 2)  # at (2, -1), its x axis along the outer y
    assert kin.into_frame(frame, 2.0, 0.0) == pytest.approx((1.0, 0.0), abs=1e-12)
    assert kin.into_frame(frame, 1.0, -1.0) == pytest.approx((0.0, 1.0), abs=1e-12)
    assert kin.out_of_frame(frame, 0.0, 1.0) == pytest.approx((1.0, -1.0), abs=1e-12)
    rng = np.random.default_rng(0)
    for x0, y0, yaw0, x, y in rng.uniform(-10.0, 10.0, (50, 5)):
        f = (float(x0), float(y0), float(yaw0))
        back = kin.out_of_frame(f, *kin.into_frame(f, float(x), float(y)))
        assert back == pytest.approx((x, y), abs=1e-9)
        # a distance is the same in both frames
        px, py = kin.into_frame(f, float(x), float(y))
        assert math.hypot(px, py) == pytest.approx(math.hypot(x - x0, y - y0), rel=1e-12)
