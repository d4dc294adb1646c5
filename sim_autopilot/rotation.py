"""Small rotation helpers. R maps body FRD vectors to NED; Euler angles are ZYX (yaw, pitch, roll)."""

from __future__ import annotations

import math

import numpy as np

G_M_S2 = 9.80665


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


def log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix r."""
    cos_angle = max(-1.0, min(1.0, (r[0, 0] + r[1, 1] + r[2, 2] - 1) / 2))
    angle = math.acos(cos_angle)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-6:
        return 0.5 * v
    return (angle / (2 * math.sin(angle))) * v


def body_z_to_matrix(body_z_ned: np.ndarray, yaw_rad: float) -> np.ndarray:
    """PX4's bodyzToAttitude: the attitude whose body z axis is ``body_z_ned`` with the given yaw."""
    z = body_z_ned / np.linalg.norm(body_z_ned)
    y_c = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    x = cross3(y_c, z)
    if z[2] < 0:  # upside down: keep the heading meaningful
        x = -x
    x /= np.linalg.norm(x)
    y = cross3(z, x)
    return np.column_stack((x, y, z))


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi
