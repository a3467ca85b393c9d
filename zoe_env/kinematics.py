"""The paper's kinematics and controllers, eqs. (1)-(12), as a pure library.

Seegmiller & Wettergreen, *Control of a passively steered rover using 3-D
kinematics*, IROS 2011; the equations and every judgement call (A1-A21) are
restated in ``docs/controller.md``.

Conventions (fixed public API):

* robot frame x right, y forward, z up; angles in rad, lengths in m;
* wheel velocities are linear rim speeds in m/s (divide by Rw for rad/s);
* wheel order FL, FR, RL, RR; 2-vectors are ordered (front, rear);
* θ is the axle steer relative to the body, counter-clockwise seen from above;
  φ is the *front* axle's roll (the rear is -φ, the roll-averaging linkage);
  γ, β, α are body roll (right side down), pitch (nose up) and yaw (CCW).

This module imports numpy and :mod:`math` only, never MuJoCo. The control-loop
functions (Algorithms 1 and 2) work on Python floats through :mod:`math`
because numpy's per-call overhead dominates 2x2 problems.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from zoe_env.geometry import ZOE, RoverGeometry

__all__ = [
    "ConvergenceError",
    "FeedforwardScaler",
    "SteerSolution",
    "alpha_minus_psi",
    "body_angles_from_matrix",
    "body_rotation",
    "compensated_steer_angles",
    "into_frame",
    "nominal_steer_angle",
    "out_of_frame",
    "roll_inferred_height",
    "slope_scale",
    "wheel_contact_points",
    "wheel_slip",
    "wheel_velocities_2d",
    "wheel_velocities_3d",
    "wrap_angle",
]


def wrap_angle(angle: float) -> float:
    """Return ``angle`` wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def into_frame(frame: tuple[float, float, float], x: float, y: float) -> tuple[float, float]:
    """Return the point (x, y) seen from the planar frame whose pose (x0, y0, yaw0) is ``frame``."""
    x0, y0, yaw0 = frame
    c, s = math.cos(yaw0), math.sin(yaw0)
    dx, dy = x - x0, y - y0
    return c * dx + s * dy, -s * dx + c * dy


def out_of_frame(frame: tuple[float, float, float], x: float, y: float) -> tuple[float, float]:
    """Return the point (x, y) of the planar frame ``frame`` (x0, y0, yaw0) in the frame it is posed in."""
    x0, y0, yaw0 = frame
    c, s = math.cos(yaw0), math.sin(yaw0)
    return x0 + c * x - s * y, y0 + s * x + c * y


# A9: below this summed height difference (m) of the two sides, Algorithm 1
# averages the two skew estimates without weights.
FLAT_SIDES_EPS = 1e-6
# Algorithm 2: a wheel that rolled less than this (m) in one step gives s = 1.
MIN_ROLL_DISTANCE = 1e-9
# A11: central-difference step (rad) of Algorithm 1's numerical Jacobian.
JACOBIAN_STEP = 1e-7
# A10: the paper gives no Newton threshold; Algorithm 1 stops at max |e| below this (rad), or
# gives up after this many updates.
NEWTON_TOL = 1e-10
NEWTON_MAX_ITER = 20
# Eq. (12) is undefined for a stopped wheel; below this rim speed (m/s) it raises.
MIN_RIM_SPEED = 1e-9

FloatArray = NDArray[np.float64]


class ConvergenceError(RuntimeError):
    """Raised when Algorithm 1's Newton iteration does not converge.

    ``last`` holds the final iterate, for diagnosis only; it is not a solution.
    """

    def __init__(self, message: str, last: SteerSolution) -> None:
        super().__init__(message)
        self.last = last


@dataclass(frozen=True)
class SteerSolution:
    """Result of Algorithm 1: the compensated steer angles θ̃comp (rad).

    ``iterations`` counts Newton updates (0 when the nominal angles already
    solve it, e.g. on flat ground); the paper's while-loop makes one more pass
    (A10). ``residual`` is max |e| (rad) at the returned angles.
    """

    front: float
    rear: float
    alpha_minus_psi: float
    iterations: int
    residual: float

    def as_array(self) -> FloatArray:
        """Return ``[front, rear]`` as a float array."""
        return np.array([self.front, self.rear])


# ---------------------------------------------------------------------------
# input checks


def _real(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise ValueError naming ``name``; inf and NaN pass."""
    if isinstance(value, float):
        return value
    if np.ndim(value) != 0:
        raise ValueError(f"{name} must be a scalar, got an array of shape {np.shape(value)}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None


def _scalar(name: str, value: Any) -> float:
    """Return ``value`` as a finite float, or raise ValueError naming ``name``."""
    number = _real(name, value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {number!r}")
    return number


def _vector(name: str, value: ArrayLike, size: int) -> FloatArray:
    """Return ``value`` as a finite float array of shape (size,), or raise ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape ({size},), got {value!r}") from None
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _radius(turn_radius: Any) -> float:
    """Return the turn radius as a float; ±inf means straight, 0 and NaN are rejected."""
    radius = _real("turn_radius", turn_radius)
    if math.isnan(radius) or radius == 0.0:
        raise ValueError(f"turn_radius must be non-zero and not NaN (±inf = straight), got {radius!r}")
    return radius


# ---------------------------------------------------------------------------
# eqs. (4)-(7): wheel contact points


def _points(trig: Sequence[Any], geometry: RoverGeometry) -> tuple[list[Any], list[Any], list[Any]]:
    """Return (xs, ys, zs) of the four wheel points, FL, FR, RL, RR.

    ``trig`` holds cos and sin, in pairs, of the front and rear steer, the
    front roll, and the body roll, pitch and yaw. Only +, - and * are used, so the
    values may be floats (the control-loop fast path) or broadcastable arrays.
    """
    ctf, stf, ctr, s_tr, cpf, spf, cg, sg, cb, sb, ca, sa = trig
    half_l = 0.5 * geometry.length
    body = (cg, sg, cb, sb, ca, sa)
    fxl, fyl, fzl, fxr, fyr, fzr = _axle_points(ctf, stf, _axle_frame(spf, half_l, cpf, body, geometry))
    rear = _axle_frame(-spf, -half_l, cpf, body, geometry)  # rear roll = -front
    rxl, ryl, rzl, rxr, ryr, rzr = _axle_points(ctr, s_tr, rear)
    return [fxl, fxr, rxl, rxr], [fyl, fyr, ryl, ryr], [fzl, fzr, rzl, rzr]


_AxleFrame = tuple[Any, ...]


def _axle_frame(sp: Any, jy: float, cpf: Any, body: Sequence[Any], geometry: RoverGeometry) -> _AxleFrame:
    """Return the steer-independent factors of one axle's wheel points, for :func:`_axle_points`.

    ``sp`` is the sine of the axle's roll, ``jy`` its joint's y, ``cpf`` the cosine of the roll;
    ``body`` holds cos and sin of roll, pitch and yaw. Each factor is the leading product of
    its expression in eqs. (5)-(7), so the points come out bit for bit as if written in full.
    """
    cg, sg, cb, sb, ca, sa = body
    half_b = 0.5 * geometry.axle_width
    h = geometry.joint_to_contact
    left = (cpf * -half_b, -sp * -half_b, -half_b)  # sx = -B/2
    right = (cpf * half_b, -sp * half_b, half_b)  # sx = +B/2
    return (*left, *right, sp * h, cpf * h, jy, cg, sg, -sg, cb, sb, ca, sa)


def _axle_points(ct: Any, st: Any, frame: _AxleFrame) -> tuple[Any, Any, Any, Any, Any, Any]:
    """Return (x_left, y_left, z_left, x_right, y_right, z_right) of one axle, eqs. (5)-(7).

    ``ct``, ``st`` are cos and sin of the axle's steer, ``frame`` the axle's
    :func:`_axle_frame`: the steer is the one thing Algorithm 1's iteration changes.
    """
    cs_l, ss_l, sx_l, cs_r, ss_r, sx_r, sp_h, cp_h, jy, cg, sg, nsg, cb, sb, ca, sa = frame
    # eq. (6) applied to eq. (5): Rot_y(φ) Rot_z(θ) (sx, 0, -h) + (0, jy, 0)
    px, py, pz = cs_l * ct - sp_h, sx_l * st + jy, ss_l * ct - cp_h
    # eq. (7): Rot_z(α) Rot_x(β) Rot_y(γ)
    qx, qz = cg * px + sg * pz, nsg * px + cg * pz
    ry = cb * py - sb * qz
    xl, yl, zl = ca * qx - sa * ry, sa * qx + ca * ry, sb * py + cb * qz
    px, py, pz = cs_r * ct - sp_h, sx_r * st + jy, ss_r * ct - cp_h
    qx, qz = cg * px + sg * pz, nsg * px + cg * pz
    ry = cb * py - sb * qz
    return xl, yl, zl, ca * qx - sa * ry, sa * qx + ca * ry, sb * py + cb * qz


def wheel_contact_points(
    theta_front: ArrayLike,
    theta_rear: ArrayLike,
    phi_front: ArrayLike,
    gamma: ArrayLike,
    beta: ArrayLike,
    alpha: ArrayLike = 0.0,
    x: ArrayLike = 0.0,
    y: ArrayLike = 0.0,
    z: ArrayLike = 0.0,
    geometry: RoverGeometry = ZOE,
) -> FloatArray:
    """Return the four wheel contact points in world coordinates, eqs. (4)-(7).

    Rows are FL, FR, RL, RR; columns x, y, z (m). Scalar inputs give shape
    (4, 3); broadcastable array inputs of shape S give shape S + (4, 3).
    The contact point is fixed in the axle frame, D + Rw below the joint (A15).
    """
    names = ("theta_front", "theta_rear", "phi_front", "gamma", "beta", "alpha", "x", "y", "z")
    raw = (theta_front, theta_rear, phi_front, gamma, beta, alpha, x, y, z)
    if all(isinstance(v, float | int) for v in raw):  # scalar fast path through math
        f = [_scalar(n, v) for n, v in zip(names, raw, strict=True)]
        trig = [fn(angle) for angle in f[:6] for fn in (math.cos, math.sin)]
        xs, ys, zs = _points(trig, geometry)
        return np.array([[xi + f[6], yi + f[7], zi + f[8]] for xi, yi, zi in zip(xs, ys, zs, strict=True)])
    vals = []
    for name, value in zip(names, raw, strict=True):
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numeric, got {value!r}") from None
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
        vals.append(arr)
    try:
        vals = list(np.broadcast_arrays(*vals))
    except ValueError:
        shapes = {n: v.shape for n, v in zip(names, vals, strict=True)}
        raise ValueError(f"pose arguments must broadcast together, got shapes {shapes}") from None
    tf, tr, pf, g, b, a, tx, ty, tz = vals
    arr_trig: list[Any] = [fn(angle) for angle in (tf, tr, pf, g, b, a) for fn in (np.cos, np.sin)]
    xs, ys, zs = _points(arr_trig, geometry)
    out = np.empty((*tf.shape, 4, 3))
    for i in range(4):
        out[..., i, 0] = xs[i] + tx
        out[..., i, 1] = ys[i] + ty
        out[..., i, 2] = zs[i] + tz
    return out


def body_rotation(gamma: float, beta: float, alpha: float = 0.0) -> FloatArray:
    """Return the 3x3 rotation Rot_z(α) Rot_x(β) Rot_y(γ) of eq. (7), paper frame."""
    cg, sg = math.cos(gamma), math.sin(gamma)
    cb, sb = math.cos(beta), math.sin(beta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]])
    ry = np.array([[cg, 0.0, sg], [0.0, 1.0, 0.0], [-sg, 0.0, cg]])
    out: FloatArray = rz @ rx @ ry
    return out


def body_angles_from_matrix(rotation: ArrayLike) -> tuple[float, float, float]:
    """Return (γ, β, α) (rad) of a paper-frame rotation R = Rot_z(α) Rot_x(β) Rot_y(γ).

    Inverse of :func:`body_rotation` for |β| < π/2.
    """
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"rotation must be a finite 3x3 matrix, got shape {r.shape}")
    beta = math.asin(max(-1.0, min(1.0, float(r[2, 1]))))
    gamma = math.atan2(-float(r[2, 0]), float(r[2, 2]))
    alpha = math.atan2(-float(r[0, 1]), float(r[1, 1]))
    return gamma, beta, alpha


# ---------------------------------------------------------------------------
# eqs. (1)-(3): the 2-D and 3-D control laws


def nominal_steer_angle(turn_radius: float, geometry: RoverGeometry = ZOE) -> float:
    """Return θ̃ = atan(L / (2 R̃)) (rad), eq. (2); R̃ = ±inf (straight) gives 0.0.

    R̃ > 0 turns left (counter-clockwise), with the ICR on the left (A6).
    """
    r = _radius(turn_radius)
    if math.isinf(r):
        return 0.0
    return math.atan(geometry.length / (2.0 * r))


def _feedforward(speed: float, turn_radius: float, geometry: RoverGeometry) -> tuple[float, float, float]:
    """Return (θ̃, left, right) feedforward rim speeds (m/s) of eqs. (1) and (3).

    A4: the 3-D law keeps the feedforward on 1/cos θ̃ (not 1/cos θ̃comp); this
    is the one place that choice is made.
    """
    theta = nominal_steer_angle(turn_radius, geometry)
    omega = 0.0 if math.isinf(turn_radius) else speed / turn_radius
    axle = speed / math.cos(theta)
    half_b = 0.5 * geometry.axle_width
    return theta, axle - half_b * omega, axle + half_b * omega


def wheel_velocities_2d(
    speed: float,
    turn_radius: float,
    theta_front: float,
    theta_rear: float,
    kp: float | None = None,
    geometry: RoverGeometry = ZOE,
) -> FloatArray:
    """Return the 2-D law's rim speeds (m/s) FL, FR, RL, RR, eq. (1) on both axles.

    ``speed`` is the commanded body-centre speed Ṽ (m/s), ``turn_radius`` R̃
    (m, ±inf straight), ``theta_*`` the measured steer angles (rad). The front
    axle's target is +θ̃ and the rear's -θ̃ (symmetric steering, A3).
    """
    speed = _scalar("speed", speed)
    turn_radius = _radius(turn_radius)
    theta_front = _scalar("theta_front", theta_front)
    theta_rear = _scalar("theta_rear", theta_rear)
    gain = geometry.kp if kp is None else _scalar("kp", kp)
    theta, ff_l, ff_r = _feedforward(speed, turn_radius, geometry)
    err_f = gain * (theta - theta_front)
    err_r = gain * (-theta - theta_rear)
    return np.array([ff_l - err_f, ff_r + err_f, ff_l - err_r, ff_r + err_r])


def wheel_velocities_3d(
    speed: float,
    turn_radius: float,
    theta_front: float,
    theta_rear: float,
    theta_comp_front: float,
    theta_comp_rear: float,
    s_comp: ArrayLike,
    kp: float | None = None,
    geometry: RoverGeometry = ZOE,
) -> FloatArray:
    """Return the 3-D law's rim speeds (m/s) FL, FR, RL, RR, eq. (3).

    ``theta_comp_*`` are Algorithm 1's targets (rad) and ``s_comp`` the four
    feedforward scales of Algorithm 2; s_comp multiplies the feedforward only.
    """
    speed = _scalar("speed", speed)
    turn_radius = _radius(turn_radius)
    theta_front = _scalar("theta_front", theta_front)
    theta_rear = _scalar("theta_rear", theta_rear)
    comp_f = _scalar("theta_comp_front", theta_comp_front)
    comp_r = _scalar("theta_comp_rear", theta_comp_rear)
    scale = _vector("s_comp", s_comp, 4).tolist()
    gain = geometry.kp if kp is None else _scalar("kp", kp)
    rims = _wheel_velocities_3d(
        speed, turn_radius, theta_front, theta_rear, comp_f, comp_r, scale, gain, geometry
    )
    return np.array(rims, dtype=np.float64)


def _wheel_velocities_3d(
    speed: float,
    turn_radius: float,
    theta_front: float,
    theta_rear: float,
    comp_f: float,
    comp_r: float,
    scale: Sequence[float],
    gain: float,
    geometry: RoverGeometry,
) -> list[float]:
    """Return eq. (3)'s rim speeds for checked input: :func:`wheel_velocities_3d` without the checks."""
    _, ff_l, ff_r = _feedforward(speed, turn_radius, geometry)
    err_f = gain * (comp_f - theta_front)
    err_r = gain * (comp_r - theta_rear)
    return [
        scale[0] * ff_l - err_f,
        scale[1] * ff_r + err_f,
        scale[2] * ff_l - err_r,
        scale[3] * ff_r + err_r,
    ]


# ---------------------------------------------------------------------------
# Algorithm 1 (eqs. 8-11): compensated steer angles


def _level_points(
    tf: float, tr: float, phi: float, cg: float, sg: float, cb: float, sb: float, geometry: RoverGeometry
) -> tuple[list[float], list[float], list[float]]:
    """Return wheel points for α = 0 and no translation: the scalar fast path."""
    c, s = math.cos, math.sin
    return _points((c(tf), s(tf), c(tr), s(tr), c(phi), s(phi), cg, sg, cb, sb, 1.0, 0.0), geometry)


def _skew(dxl: float, dyl: float, dzl: float, dxr: float, dyr: float, dzr: float) -> float:
    """Return α - ψ from the left and right rear→front wheel vectors, eqs. (8)-(9), A7 and A9."""
    skew_l = math.atan2(dxl, dyl)  # A7: atan2(dx, dy) rotates rear->front onto +y
    skew_r = math.atan2(dxr, dyr)
    hl, hr = abs(dzl), abs(dzr)
    if hl + hr < FLAT_SIDES_EPS:
        return 0.5 * (skew_l + skew_r)
    return (hl * skew_r + hr * skew_l) / (hl + hr)  # the flatter side counts more


def alpha_minus_psi(points: ArrayLike) -> float:
    """Return the yaw-minus-heading estimate α - ψ (rad) of eqs. (8)-(9).

    ``points`` are the four wheel points (4, 3), rows FL, FR, RL, RR, of a body
    with α = 0. ``Rot_z(α - ψ)`` turns the (weighted) rear→front wheel vectors
    onto +y, the heading (A7).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape != (4, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"points must be a finite (4, 3) array, got shape {p.shape}")
    (flx, fly, flz), (frx, fry, frz), (rlx, rly, rlz), (rrx, rry, rrz) = p.tolist()
    return _skew(flx - rlx, fly - rly, flz - rlz, frx - rrx, fry - rry, frz - rrz)


_Axle = tuple[float, float, float, float, float, float]  # an axle's _axle_points


def _heading_error(
    front: _Axle, rear: _Axle, nominal: float, fixed_skew: float | None
) -> tuple[float, float, float]:
    """Return (e_front, e_rear, α - ψ) for the axles' level wheel points, eqs. (10)-(11)."""
    fxl, fyl, fzl, fxr, fyr, fzr = front
    rxl, ryl, rzl, rxr, ryr, rzr = rear
    if fixed_skew is None:
        skew = _skew(fxl - rxl, fyl - ryl, fzl - rzl, fxr - rxr, fyr - ryr, fzr - rzr)
    else:
        skew = fixed_skew
    ca, sa = math.cos(skew), math.sin(skew)
    # eq. (10): rotate into the heading frame; only x and y matter for eq. (11)
    psi_f = math.atan2(
        (sa * fxr + ca * fyr) - (sa * fxl + ca * fyl), (ca * fxr - sa * fyr) - (ca * fxl - sa * fyl)
    )
    psi_r = math.atan2(
        (sa * rxr + ca * ryr) - (sa * rxl + ca * ryl), (ca * rxr - sa * ryr) - (ca * rxl - sa * ryl)
    )
    return nominal - psi_f, -nominal - psi_r, skew


def compensated_steer_angles(
    theta_nominal: float,
    phi_front: float,
    gamma: float,
    beta: float,
    geometry: RoverGeometry = ZOE,
    tol: float = NEWTON_TOL,
    max_iter: int = NEWTON_MAX_ITER,
    alpha_minus_psi: float | None = None,
) -> SteerSolution:
    """Solve Algorithm 1 for the compensated steer angles θ̃comp (rad).

    Newton's method from ``[θ̃, -θ̃]`` on e = θ̃_nom - ψ_axle, with α - ψ
    re-estimated from every iterate (A8) unless ``alpha_minus_psi`` fixes it,
    and a central-difference 2x2 Jacobian (A11). Converged when max |e| < tol.

    Raises ValueError for non-finite input and :class:`ConvergenceError` when
    ``max_iter`` updates do not converge or the Jacobian is singular.
    """
    nominal = _scalar("theta_nominal", theta_nominal)
    phi = _scalar("phi_front", phi_front)
    gamma = _scalar("gamma", gamma)
    beta = _scalar("beta", beta)
    fixed = None if alpha_minus_psi is None else _scalar("alpha_minus_psi", alpha_minus_psi)
    if not (tol > 0.0 and math.isfinite(tol)):
        raise ValueError(f"tol must be finite and > 0, got {tol!r}")
    if max_iter < 0:
        raise ValueError(f"max_iter must be >= 0, got {max_iter!r}")
    return _compensated_steer_angles(nominal, phi, gamma, beta, geometry, tol, max_iter, fixed)


def _compensated_steer_angles(
    nominal: float,
    phi: float,
    gamma: float,
    beta: float,
    geometry: RoverGeometry = ZOE,
    tol: float = NEWTON_TOL,
    max_iter: int = NEWTON_MAX_ITER,
    fixed: float | None = None,
) -> SteerSolution:
    """Solve Algorithm 1 for finite floats: :func:`compensated_steer_angles` without the checks."""
    # the level body (α = 0): the same points as _level_points, one axle at a time, so that each
    # Jacobian column recomputes only the axle whose steer it moves
    body = (math.cos(gamma), math.sin(gamma), math.cos(beta), math.sin(beta), 1.0, 0.0)
    cpf, spf = math.cos(phi), math.sin(phi)
    half_l = 0.5 * geometry.length
    front_frame = _axle_frame(spf, half_l, cpf, body, geometry)
    rear_frame = _axle_frame(-spf, -half_l, cpf, body, geometry)
    x0, x1 = nominal, -nominal
    h = JACOBIAN_STEP

    def front(a: float) -> _Axle:
        return _axle_points(math.cos(a), math.sin(a), front_frame)

    def rear(b: float) -> _Axle:
        return _axle_points(math.cos(b), math.sin(b), rear_frame)

    def err(f: _Axle, r: _Axle) -> tuple[float, float, float]:
        return _heading_error(f, r, nominal, fixed)

    f0, r1 = front(x0), rear(x1)
    e0, e1, skew = err(f0, r1)
    for k in range(max_iter + 1):
        residual = max(abs(e0), abs(e1))
        if residual < tol:
            return SteerSolution(x0, x1, skew, k, residual)
        if k == max_iter:
            break
        p0, p1, _ = err(front(x0 + h), r1)
        m0, m1, _ = err(front(x0 - h), r1)
        q0, q1, _ = err(f0, rear(x1 + h))
        n0, n1, _ = err(f0, rear(x1 - h))
        j00, j10 = (p0 - m0) / (2 * h), (p1 - m1) / (2 * h)
        j01, j11 = (q0 - n0) / (2 * h), (q1 - n1) / (2 * h)
        det = j00 * j11 - j01 * j10
        if not math.isfinite(det) or abs(det) < 1e-12:
            last = SteerSolution(x0, x1, skew, k, residual)
            raise ConvergenceError(f"Algorithm 1: singular Jacobian (det={det:.3g}) at iterate {k}", last)
        # x <- x - J^-1 e
        x0 -= (j11 * e0 - j01 * e1) / det
        x1 -= (-j10 * e0 + j00 * e1) / det
        f0, r1 = front(x0), rear(x1)
        e0, e1, skew = err(f0, r1)
    last = SteerSolution(x0, x1, skew, max_iter, max(abs(e0), abs(e1)))
    raise ConvergenceError(
        f"Algorithm 1 did not converge in {max_iter} iterations "
        f"(residual {last.residual:.3g} rad, tol {tol:g})",
        last,
    )


# ---------------------------------------------------------------------------
# Algorithm 2: feedforward scale s_comp, and slip (eq. 12)


def slope_scale(
    dh_wheel: float, omega_enc: float, dt: float, geometry: RoverGeometry = ZOE
) -> tuple[float, float]:
    """Return (slope (rad), s_comp) for one wheel and one step of Algorithm 2.

    ``dh_wheel`` is the wheel point's rise (m) over the step, ``omega_enc`` the
    encoder rate (rad/s) and ``dt`` the step (s). slope = asin(Δh / (Rw |ω| Δt))
    with the argument clipped to [-1, 1]; s_comp = min(1/cos(slope), cap). A
    wheel that hardly rolled gives (0.0, 1.0).
    """
    dh_wheel = _scalar("dh_wheel", dh_wheel)
    omega_enc = _scalar("omega_enc", omega_enc)
    dt = _scalar("dt", dt)
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    return _slope_scale(dh_wheel, omega_enc, dt, geometry.wheel_radius, geometry.s_comp_cap)


def _slope_scale(dh: float, omega: float, dt: float, radius: float, cap: float) -> tuple[float, float]:
    dist = radius * abs(omega) * dt  # reverse driving gives the same s_comp
    if dist < MIN_ROLL_DISTANCE:
        return 0.0, 1.0
    slope = math.asin(max(-1.0, min(1.0, dh / dist)))
    return slope, _scale_of_slope(slope, cap)


def _scale_of_slope(slope: float, cap: float) -> float:
    cos = math.cos(slope)
    return cap if cos * cap <= 1.0 else 1.0 / cos


class FeedforwardScaler:
    """Algorithm 2 over all four wheels: the feedforward scales s_comp.

    Each wheel's height z_rel is computed from the measured pose with eqs.
    (4)-(7) at α = 0; the wheel's rise over a step is
    Δh = z_rel(t) - z_rel(t-1) + Δh_robot(t) (A13). The first update after
    :meth:`reset` has no history and returns ones.

    ``slope_smoothing`` in [0, 1) is the weight an exponential moving average
    keeps of the previous slope estimate; 0 (the default, the paper as written)
    applies none.
    """

    def __init__(self, geometry: RoverGeometry = ZOE, slope_smoothing: float = 0.0) -> None:
        smoothing = _scalar("slope_smoothing", slope_smoothing)
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"slope_smoothing must be in [0, 1), got {slope_smoothing!r}")
        self.geometry = geometry
        self.slope_smoothing = smoothing
        self._z_prev: list[float] | None = None
        self._slopes = [0.0, 0.0, 0.0, 0.0]

    @property
    def slopes(self) -> FloatArray:
        """Return the last slope estimate of each wheel (rad), FL, FR, RL, RR."""
        return np.array(self._slopes)

    def reset(self) -> None:
        """Forget the previous step (call at the start of an episode)."""
        self._z_prev = None
        self._slopes = [0.0, 0.0, 0.0, 0.0]

    def update(
        self,
        theta_front: float,
        theta_rear: float,
        phi_front: float,
        gamma: float,
        beta: float,
        dh_robot: float,
        omega_enc: ArrayLike,
        dt: float,
    ) -> FloatArray:
        """Return s_comp (4,) for this step from the measured pose and wheel rates.

        ``dh_robot`` is the rise (m) of the robot origin over the step,
        ``omega_enc`` the four encoder rates (rad/s) and ``dt`` the step (s).
        """
        tf = _scalar("theta_front", theta_front)
        tr = _scalar("theta_rear", theta_rear)
        phi = _scalar("phi_front", phi_front)
        gamma = _scalar("gamma", gamma)
        beta = _scalar("beta", beta)
        dh_robot = _scalar("dh_robot", dh_robot)
        omega = _vector("omega_enc", omega_enc, 4).tolist()
        dt = _scalar("dt", dt)
        if dt <= 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        return np.array(self._update(tf, tr, phi, gamma, beta, dh_robot, omega, dt), dtype=np.float64)

    def _update(
        self,
        tf: float,
        tr: float,
        phi: float,
        gamma: float,
        beta: float,
        dh_robot: float,
        omega: Sequence[float],
        dt: float,
    ) -> list[float]:
        """Return s_comp for finite floats and dt > 0: :meth:`update` without the checks."""
        trig = (math.cos(gamma), math.sin(gamma), math.cos(beta), math.sin(beta))
        _, _, z = _level_points(tf, tr, phi, *trig, self.geometry)
        prev, self._z_prev = self._z_prev, z
        if prev is None:
            return [1.0, 1.0, 1.0, 1.0]
        g = self.geometry
        a = self.slope_smoothing
        scales = []
        for i in range(4):
            slope, _ = _slope_scale(z[i] - prev[i] + dh_robot, omega[i], dt, g.wheel_radius, g.s_comp_cap)
            if a > 0.0:
                slope = a * self._slopes[i] + (1.0 - a) * slope
            self._slopes[i] = slope
            scales.append(_scale_of_slope(slope, g.s_comp_cap))
        return scales


def wheel_slip(v_center: float, omega_enc: float, geometry: RoverGeometry = ZOE) -> float:
    """Return the wheel slip (1 - V / (Rw ω)) × 100 (%), eq. (12).

    ``v_center`` is the wheel centre's speed (m/s) in the wheel's plane, signed
    along its rolling direction; ``omega_enc`` the encoder rate (rad/s).
    Positive slip means the wheel spins (climbing), negative that it slides
    (A17). Raises ValueError near a stopped wheel, where slip is undefined.
    """
    v_center = _scalar("v_center", v_center)
    omega_enc = _scalar("omega_enc", omega_enc)
    rim = geometry.wheel_radius * omega_enc
    if abs(rim) < MIN_RIM_SPEED:
        raise ValueError(f"wheel_slip is undefined for a stopped wheel (omega_enc={omega_enc!r} rad/s)")
    return (1.0 - v_center / rim) * 100.0


def roll_inferred_height(gamma: float, phi_front: float, geometry: RoverGeometry = ZOE) -> float:
    """Return the robot origin's height (m) above flat ground inferred from roll alone.

    The paper's experiments inferred Δh_robot from axle roll "assuming only positive obstacles":
    each axle's lower wheel stays on the ground, so its joint stands (B/2)|sin ρ| + (D + Rw) cos ρ
    high, with ρ = γ ± φ the axle's roll against the ground; the origin is midway between the two
    joints.
    """
    h = 0.0
    for rho in (gamma + phi_front, gamma - phi_front):
        h += 0.5 * geometry.axle_width * abs(math.sin(rho)) + geometry.joint_to_contact * math.cos(rho)
    return 0.5 * h
