"""Small rotation helpers. R maps body FRD vectors to NED; Euler angles are ZYX (yaw, pitch, roll)."""

from __future__ import annotations

import math

import numpy as np

G_M_S2 = 9.80665

Vec3 = tuple[float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]  # 3x3, row-major


def euler_to_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_euler(r: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians."""
    pitch = -math.asin(max(-1.0, min(1.0, r[2, 0])))
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def matrix_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z), Hamilton convention, as MAVLink ATTITUDE_QUATERNION wants it."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    if r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        return (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    if r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        return (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
    return (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (numpy's cross costs ~50 us a call on vectors this small)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector w (Rodrigues)."""
    angle = math.sqrt(float(w @ w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-9:
        return np.eye(3) + k
    return np.eye(3) + (math.sin(angle) / angle) * k + ((1 - math.cos(angle)) / angle**2) * (k @ k)


def body_z_to_flat(body_z_ned: Vec3, yaw_rad: float) -> Mat3:
    """PX4's bodyzToAttitude: the attitude whose body z axis is ``body_z_ned`` with the given yaw."""
    z0, z1, z2 = body_z_ned
    n = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    z0, z1, z2 = z0 / n, z1 / n, z2 / n
    yc0, yc1 = -math.sin(yaw_rad), math.cos(yaw_rad)
    x0, x1, x2 = yc1 * z2, -yc0 * z2, yc0 * z1 - yc1 * z0  # y_c x z
    if z2 < 0:  # upside down: keep the heading meaningful
        x0, x1, x2 = -x0, -x1, -x2
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0  # z x x
    return (x0, y0, z0, x1, y1, z1, x2, y2, z2)


def tilt_deg(r22: float) -> float:
    """A body's tilt from level, from its rotation's (2, 2) entry (body z's down component)."""
    return math.degrees(math.acos(max(-1.0, min(1.0, r22))))


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


# -- the same on plain floats, for the physics' inner loop (numpy's per-call cost dwarfs 3x3 math) --
def mat_mul(a: Mat3, b: Mat3) -> Mat3:
    """a @ b."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8,
    )  # fmt: skip


def transpose(a: Mat3) -> Mat3:
    return a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]


def exp_so3_flat(w: Vec3) -> Mat3:
    """exp_so3 on floats."""
    x, y, z = w
    angle_sq = x * x + y * y + z * z
    angle = math.sqrt(angle_sq)
    if angle < 1e-9:
        return (1.0, -z, y, z, 1.0, -x, -y, x, 1.0)
    a = math.sin(angle) / angle
    b = (1 - math.cos(angle)) / angle_sq
    return (
        1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z,
        a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z,
        -a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y),
    )  # fmt: skip


def log_so3_flat(r: Mat3) -> Vec3:
    """Rotation vector of the rotation matrix r."""
    cos_angle = max(-1.0, min(1.0, (r[0] + r[4] + r[8] - 1) / 2))
    angle = math.acos(cos_angle)
    k = 0.5 if angle < 1e-6 else angle / (2 * math.sin(angle))
    return k * (r[7] - r[5]), k * (r[2] - r[6]), k * (r[3] - r[1])
