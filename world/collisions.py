"""Collisions between the ego and other agents as oriented boxes, classified by l5kit's rule.

l5kit (``l5kit.planning.utils.detect_collision``) intersects the other box with the four sides of
the ego box and picks the side with the longest intersection: the front edge -> front, the rear
edge -> rear, either long side -> side. Here the same, with the separating axis test for overlap
and Cyrus-Beck clipping of each ego edge against the other (convex) box, in plain numpy.
"""

import numpy as np

from unity_protocol.messages import CollisionType

_EPS = 1e-9


def box_corners(xy_m: np.ndarray, yaw_rad: float, extent_m: np.ndarray) -> np.ndarray:
    """(4, 2) corners, counter-clockwise from front-left: front-left, rear-left, rear-right, front-right."""
    half_l, half_w = 0.5 * extent_m[0], 0.5 * extent_m[1]
    local = np.array([[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return local @ np.array([[c, s], [-s, c]]) + xy_m


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating axis test for two convex quadrilaterals given as (4, 2) corners."""
    for corners in (a, b):
        edges = np.roll(corners, -1, axis=0) - corners
        for axis in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() + _EPS or pb.max() <= pa.min() + _EPS:
                return False
    return True


def segment_length_inside(p0: np.ndarray, p1: np.ndarray, convex_ccw: np.ndarray) -> float:
    """Length of the segment p0-p1 inside a convex polygon with counter-clockwise corners (Cyrus-Beck)."""
    direction = p1 - p0
    t_in, t_out = 0.0, 1.0
    for a, b in zip(convex_ccw, np.roll(convex_ccw, -1, axis=0), strict=True):
        inward = np.array([-(b - a)[1], (b - a)[0]])
        num, den = inward @ (p0 - a), inward @ direction
        if abs(den) < _EPS:
            if num < 0:
                return 0.0
            continue
        t = -num / den
        if den > 0:
            t_in = max(t_in, t)
        else:
            t_out = min(t_out, t)
        if t_in >= t_out:
            return 0.0
    return float((t_out - t_in) * np.linalg.norm(direction))


def classify_collision(ego_corners: np.ndarray, other_corners: np.ndarray) -> CollisionType:
    """The ego side that overlaps the other box the most (l5kit's rule); the boxes must overlap."""
    fl, rl, rr, fr = ego_corners
    sides = [
        (CollisionType.FRONT, fr, fl),
        (CollisionType.SIDE, fl, rl),
        (CollisionType.REAR, rl, rr),
        (CollisionType.SIDE, rr, fr),
    ]
    lengths = [segment_length_inside(p0, p1, other_corners) for _, p0, p1 in sides]
    return sides[int(np.argmax(lengths))][0]


def near_ego(
    ego_xy_m: np.ndarray, ego_extent_m: np.ndarray, agents_xy_m: np.ndarray, agents_extent_m: np.ndarray
) -> np.ndarray:
    """(N,) whether each agent's centre is within reach of the ego's (the sum of the boxes' half diagonals): the
    only boxes that can overlap it. ``ego_xy_m`` (2,) one ego, or (N, 2) each agent's own world's ego."""
    reach = 0.5 * (np.hypot(*ego_extent_m) + np.hypot(agents_extent_m[:, 0], agents_extent_m[:, 1]))
    return np.asarray(np.linalg.norm(agents_xy_m - ego_xy_m, axis=1) < reach)


def collision_with(
    ego_corners: np.ndarray, agent_xy_m: np.ndarray, agent_yaw_rad: float, agent_extent_m: np.ndarray
) -> CollisionType | None:
    """The type of the ego's collision with one agent's box, None if they do not overlap."""
    other = box_corners(agent_xy_m, agent_yaw_rad, agent_extent_m)
    return classify_collision(ego_corners, other) if boxes_overlap(ego_corners, other) else None


def detect_collisions(
    ego_xy_m: np.ndarray,
    ego_yaw_rad: float,
    ego_extent_m: np.ndarray,
    agents_xy_m: np.ndarray,
    agents_yaw_rad: np.ndarray,
    agents_extent_m: np.ndarray,
    skip: np.ndarray | None = None,
) -> list[tuple[int, CollisionType]]:
    """(agent index, type) for every agent whose box overlaps the ego's now, except where ``skip`` (N,) is true
    (a world that counts each agent once skips those it has counted: boxes pass through each other, and
    would be tested and classified again at every step of the overlap)."""
    ego = box_corners(ego_xy_m, ego_yaw_rad, ego_extent_m)
    near = near_ego(ego_xy_m, ego_extent_m, agents_xy_m, agents_extent_m)
    hits = []
    for i in np.flatnonzero(near if skip is None else near & ~skip):
        kind = collision_with(ego, agents_xy_m[i], agents_yaw_rad[i], agents_extent_m[i])
        if kind is not None:
            hits.append((int(i), kind))
    return hits
