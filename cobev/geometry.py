"""Planar rigid transforms and oriented boxes.

Conventions (docs/conventions.md): world frame x east, y north, metres; yaw counter-clockwise
from +x in radians. A pose is (x, y, yaw). Transforms are named after what they map:
``agent_from_world`` takes world coordinates to agent coordinates.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def se2_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """Homogeneous 3x3 matrix of the pose (x, y, yaw): maps pose-frame points to the parent frame."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def se2_inverse(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous 3x3 rigid transform."""
    rot = matrix[:2, :2]
    out = np.eye(3)
    out[:2, :2] = rot.T
    out[:2, 2] = -rot.T @ matrix[:2, 2]
    return out


def agent_from_world(pose: np.ndarray) -> np.ndarray:
    """3x3 transform taking world (x, y, 1) into the frame of an agent at ``pose`` = (x, y, yaw)."""
    return se2_inverse(se2_matrix(*pose))


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 3x3 affine transform to points of shape (..., 2)."""
    pts = np.asarray(points, dtype=np.float64)
    return pts @ matrix[:2, :2].T + matrix[:2, 2]


def transform_poses(matrix: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Apply a rigid 3x3 transform to poses of shape (..., 3) = (x, y, yaw)."""
    poses = np.asarray(poses, dtype=np.float64)
    out = np.empty_like(poses)
    out[..., :2] = transform_points(matrix, poses[..., :2])
    out[..., 2] = wrap_angle(poses[..., 2] + np.arctan2(matrix[1, 0], matrix[0, 0]))
    return out


def box_corners(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners of oriented boxes (centre, heading, length along heading, width across).

    Args:
        xy: (..., 2) box centres.
        yaw: (...,) headings.
        length: (...,) extent along the heading.
        width: (...,) extent across the heading.

    Returns:
        (..., 4, 2) corners in order front-right, front-left, rear-left, rear-right, which is
        counter-clockwise.
    """
    xy = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = 0.5 * np.asarray(length, dtype=np.float64), 0.5 * np.asarray(width, dtype=np.float64)
    # Shape: (4, 2) unit offsets (along, across).
    unit = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
    along = unit[:, 0] * hl[..., None]  # Shape: (..., 4)
    across = unit[:, 1] * hw[..., None]
    cx = xy[..., 0, None] + along * c[..., None] - across * s[..., None]
    cy = xy[..., 1, None] + along * s[..., None] + across * c[..., None]
    return np.stack([cx, cy], axis=-1)
