"""3-D kinematics of a car on a road: attitude, angular rate and specific force, exactly.

Frames: the navigation frame ``n`` is local-level, z up, x along the car's heading at the start,
y left (Earth rotation ignored, gravity ``g`` constant: the normal gravity at the session's
latitude and height). The vehicle frame ``b``: x forward, y left, z up. Its attitude is the
Euler sequence (intrinsic z-y-x)::

    C_nb = Rz(yaw) Ry(-pitch) Rx(roll)      (vehicle to navigation; columns: vehicle axes in n)

``pitch`` nose up positive, ``roll`` left side up positive (right-hand about x), ``yaw`` left
positive. It is the convention of :func:`~imulog.recorder.simulation.trajectory.mounting_rotation`
(``Rz(yaw) Ry(-tilt) Rx(roll)``).

The car's path: speed ``v`` along the road's tangent ``u = (cos g cos y, cos g sin y, sin g)``
(``g`` the road grade, ``y`` the yaw), so ``v_n = v u`` and::

    a_n = dv/dt u + v (dg/dt du/dg + dy/dt du/dy)
    f_b = C_nb^T (a_n - g_n),  g_n = (0, 0, -g)          (specific force)
    omega_b = (droll + dyaw sin p,
               -dpitch cos r + dyaw cos p sin r,
               dpitch sin r + dyaw cos p cos r)          (rate of b against n, in b)

with ``p``, ``r`` the vehicle's pitch and roll (road grade + body pitch, road roll + body
roll). These are the exact time derivatives of the attitude and velocity; nothing is
approximated (no small angles).

Non-holonomic constraint: the car moves along the road's tangent, which is the vehicle's x axis
when the body does not pitch against the road. Body pitch ``q`` (squat and dive) turns the x axis
up against the velocity, so the velocity in the vehicle frame is ``v (cos q, -sin r sin q, -cos r
sin q)``: a small vertical (and, when rolled, sideways) velocity ``-v sin q``, e.g. -0.1 m/s at
15 m/s and q = 0.4 deg. Body roll alone (about the direction of travel) does not violate it.
"""

from __future__ import annotations

import numpy as np


def attitude_matrices(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(n, 3, 3) vehicle-to-navigation rotations ``Rz(yaw) Ry(-pitch) Rx(roll)``; angles in
    rad, (n,) each (pitch nose up, roll left side up, yaw left positive)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    rows = [
        [cy * cp, -sy * cr - cy * sp * sr, sy * sr - cy * sp * cr],
        [sy * cp, cy * cr - sy * sp * sr, -cy * sr - sy * sp * cr],
        [sp, cp * sr, cp * cr],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def body_rate(
    pitch: np.ndarray,
    roll: np.ndarray,
    yaw_rate: np.ndarray,
    pitch_rate: np.ndarray,
    roll_rate: np.ndarray,
) -> np.ndarray:
    """(n, 3) angular rate of the vehicle frame against the navigation frame, in the vehicle
    frame (rad/s), from the Euler angles (rad) and their time derivatives (rad/s)."""
    sp, cp = np.sin(pitch), np.cos(pitch)
    sr, cr = np.sin(roll), np.cos(roll)
    return np.stack(
        [
            roll_rate + yaw_rate * sp,
            -pitch_rate * cr + yaw_rate * cp * sr,
            pitch_rate * sr + yaw_rate * cp * cr,
        ],
        axis=-1,
    )


def track_direction(yaw: np.ndarray, grade: np.ndarray) -> np.ndarray:
    """(n, 3) unit tangent of the road in the navigation frame for the yaw and grade (rad)."""
    cg = np.cos(grade)
    return np.stack([cg * np.cos(yaw), cg * np.sin(yaw), np.sin(grade)], axis=-1)


def nav_acceleration(
    acceleration: np.ndarray,
    speed: np.ndarray,
    yaw: np.ndarray,
    yaw_rate: np.ndarray,
    grade: np.ndarray,
    grade_rate: np.ndarray,
) -> np.ndarray:
    """(n, 3) acceleration of the car in the navigation frame (m/s^2): the along-track
    ``acceleration`` (m/s^2) along the tangent plus ``speed`` (m/s) times the tangent's rate of
    turn (``yaw_rate``, ``grade_rate`` in rad/s; angles in rad)."""
    cg, sg = np.cos(grade), np.sin(grade)
    cy, sy = np.cos(yaw), np.sin(yaw)
    tangent = np.stack([cg * cy, cg * sy, sg], axis=-1)
    d_grade = np.stack([-sg * cy, -sg * sy, cg], axis=-1)
    d_yaw = np.stack([-cg * sy, cg * cy, np.zeros_like(cg)], axis=-1)
    return (
        acceleration[:, None] * tangent
        + (speed * grade_rate)[:, None] * d_grade
        + (speed * yaw_rate)[:, None] * d_yaw
    )


def specific_force(body_to_nav: np.ndarray, acceleration_n: np.ndarray, g: float) -> np.ndarray:
    """(n, 3) specific force in the body frame (m/s^2): ``C^T (a_n - g_n)`` with ``g_n = (0, 0,
    -g)``; an axis pointing up reads ``+g`` at rest."""
    reaction = acceleration_n + np.array([0.0, 0.0, g])
    return np.einsum("nji,nj->ni", body_to_nav, reaction)


def to_body(body_to_nav: np.ndarray, vectors_n: np.ndarray) -> np.ndarray:
    """(n, 3) navigation-frame vectors expressed in the body frame: ``C^T x`` per sample."""
    return np.einsum("nji,nj->ni", body_to_nav, vectors_n)
