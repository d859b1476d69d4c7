"""Polylines as arc-length parametrised paths (world frame, metres): the geometry roads, traffic and
the expert share.

A ``Path`` is a densely sampled polyline; positions along it are given by the arc length ``s`` from
its first point and a signed lateral offset ``d`` (positive to the left of the direction of travel).
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Path:
    """``points`` (K, 2) metres; ``s`` (K,) cumulative arc length; ``heading`` (K - 1,) segment yaw, rad."""

    points: np.ndarray
    s: np.ndarray
    heading: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    @cached_property
    def tree(self) -> cKDTree:
        """Nearest-vertex index for ``project`` (built on first use)."""
        return cKDTree(self.points)


def make_path(points: np.ndarray) -> Path:
    """A path through ``points`` (K >= 2, consecutive duplicates removed)."""
    pts = np.asarray(points, dtype=np.float64)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    pts = pts[keep]
    seg = np.diff(pts, axis=0)
    return Path(
        points=pts,
        s=np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))]),
        heading=np.unwrap(np.arctan2(seg[:, 1], seg[:, 0])),
    )


def concatenate(paths: list[Path]) -> Path:
    """One path through several that meet end to start (e.g. successive lanes)."""
    return make_path(np.concatenate([p.points for p in paths]))


def pose_at(path: Path, s_m: np.ndarray, d_m: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World (N, 2) positions and (N,) yaws at arc lengths ``s_m`` and lateral offsets ``d_m``.

    Beyond either end the path is extended straight along its end segment, so predictions past the
    map's edge stay defined.
    """
    s = np.atleast_1d(np.asarray(s_m, dtype=np.float64))
    seg = np.clip(np.searchsorted(path.s, s, side="right") - 1, 0, len(path.heading) - 1)
    return _pose(path.points, path.s, path.heading, seg, seg, s, d_m)


def project(path: Path, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length ``s`` and signed lateral offset ``d`` (left +) of (M, 2) points on the nearest segment.

    The nearest segment is one of the two at the nearest vertex (paths are densely sampled). The
    first and last segments extend to infinity, so points before the start get s < 0.
    """
    pts = np.atleast_2d(np.asarray(xy_m, dtype=np.float64))
    last_segment = len(path.heading) - 1
    _, vertex = path.tree.query(pts)
    local = np.stack([np.clip(vertex - 1, 0, last_segment), np.clip(vertex, 0, last_segment)], axis=1)  # (M, 2)
    return _project(path.points, path.s, local, local, last_segment, pts)


def _pose(
    points: np.ndarray,
    s_points: np.ndarray,
    heading: np.ndarray,
    point_index: np.ndarray,
    heading_index: np.ndarray,
    s: np.ndarray,
    d_m: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at arc lengths ``s`` on the segments starting at ``points[point_index]`` (yaw
    ``heading[heading_index]``), offset ``d_m`` to the left."""
    yaw = heading[heading_index]
    along = s - s_points[point_index]
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=-1)
    xy = points[point_index] + along[:, None] * direction + np.asarray(d_m, dtype=np.float64)[..., None] * normal
    return xy, yaw


def _project(
    points: np.ndarray,
    s_points: np.ndarray,
    local: np.ndarray,
    candidates: np.ndarray,
    last_segment: int | np.ndarray,
    pts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(s, d) of each row of ``pts`` (M, 2) on the nearer of its two candidate segments: ``candidates`` (M, 2)
    index ``points``; ``local`` are the same segments in their own path's numbering, whose first and
    ``last_segment`` extend to infinity."""
    after = candidates + 1
    a = points[candidates]
    seg = points[after] - a
    seg_len = s_points[after] - s_points[candidates]
    rel = pts[:, None, :] - a
    t = np.sum(rel * seg, axis=-1) / seg_len**2
    # np.clip, without its Python wrapper (this runs every traffic step)
    t = np.minimum(np.maximum(t, np.where(local == 0, -np.inf, 0.0)), np.where(local == last_segment, np.inf, 1.0))
    dist2 = np.sum((rel - t[..., None] * seg) ** 2, axis=-1)
    # argmin over the two candidates (the first of equals; a NaN wins), without argmin and arange: numpy lets go
    # of the interpreter lock in those even for tiny arrays, and a world thread then waits to get it back
    second = (dist2[:, 1] < dist2[:, 0]) | (np.isnan(dist2[:, 1]) & ~np.isnan(dist2[:, 0]))
    k, t, seg_len = (np.where(second, x[:, 1], x[:, 0]) for x in (candidates, t, seg_len))
    seg, rel = (np.where(second[:, None], x[:, 1], x[:, 0]) for x in (seg, rel))
    cross = seg[:, 0] * rel[:, 1] - seg[:, 1] * rel[:, 0]
    return s_points[k] + t * seg_len, cross / seg_len


# The bundle's nearest-vertex tree lifts path k's points to height k * _PATH_SEPARATION_M: no point of another
# path is nearer to a query at that height than any of path k's (coordinates are within 1e6 m, the wire's
# bound), and within a path the squared distances are the same sums as in the plane, to the bit (dz = 0).
_PATH_SEPARATION_M = 1e7


@dataclass(frozen=True)
class PathBundle:
    """Several paths' arrays end to end, so that poses on and projections onto all of them take one pass of
    numpy calls (traffic asks for every agent's path every step). Each result is, to the bit, what
    ``pose_at`` / ``project`` give on the path alone: the same operations on the same numbers."""

    paths: tuple[Path, ...]
    points: np.ndarray  # (sum K, 2) every path's points
    s: np.ndarray  # (sum K,)
    heading: np.ndarray  # (sum K - P,)
    point_start: np.ndarray  # (P,) index of each path's first point in ``points``
    heading_start: np.ndarray  # (P,) index of each path's first segment in ``heading``
    last_segment: np.ndarray  # (P,) each path's last segment index, its own numbering
    path_number: np.ndarray  # (P,) 0 .. P - 1
    # (sum K,) path number + 1j * arc length: numpy orders complex numbers by real part, then imaginary part,
    # so one searchsorted over it is every path's own searchsorted over its ``s``, offset by ``point_start``.
    path_and_s: np.ndarray

    @classmethod
    def of(cls, paths: tuple[Path, ...]) -> "PathBundle":
        """The bundle of ``paths`` (none: an empty bundle)."""
        points = np.array([len(p.points) for p in paths], dtype=np.intp)
        s = np.concatenate([np.zeros(0), *(p.s for p in paths)])
        return cls(
            paths=paths,
            points=np.concatenate([np.zeros((0, 2)), *(p.points for p in paths)]),
            s=s,
            heading=np.concatenate([np.zeros(0), *(p.heading for p in paths)]),
            point_start=np.cumsum(points) - points,
            heading_start=np.cumsum(points - 1) - (points - 1),
            last_segment=points - 2,
            path_number=np.arange(len(paths)),
            path_and_s=_complex(np.repeat(np.arange(len(paths)), points), s),
        )

    @cached_property
    def tree(self) -> cKDTree:
        """Nearest-vertex index over every path's points at its own height (built on first use)."""
        height = np.repeat(_PATH_SEPARATION_M * self.path_number, np.diff([*self.point_start, len(self.s)]))
        return cKDTree(np.column_stack([self.points, height]))

    def pose_at(
        self, path_index: np.ndarray, s_m: np.ndarray, d_m: np.ndarray | float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) positions and (N,) yaws: ``pose_at(paths[path_index[i]], s_m[i], d_m[i])`` for every i."""
        s = np.asarray(s_m, dtype=np.float64)
        start, seg = self.point_start[path_index], self._segment(path_index, s)
        return _pose(self.points, self.s, self.heading, start + seg, self.heading_start[path_index] + seg, s, d_m)

    def yaw_at(self, path_index: np.ndarray, s_m: np.ndarray) -> np.ndarray:
        """(N,) yaws: ``pose_at(...)[1]`` without the positions."""
        return self.heading[self.heading_start[path_index] + self._segment(path_index, s_m)]

    def _segment(self, path_index: np.ndarray, s_m: np.ndarray) -> np.ndarray:
        """(N,) the segment, in its own path's numbering, that ``pose_at`` puts arc length ``s_m[i]`` on."""
        count = np.searchsorted(self.path_and_s, _complex(path_index, s_m), side="right") - self.point_start[path_index]
        return np.minimum(np.maximum(count - 1, 0), self.last_segment[path_index])  # np.clip, without its wrapper

    def project(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, M) arc lengths and lateral offsets of (M, 2) points on each path (``project`` per path)."""
        pts = np.atleast_2d(np.asarray(xy_m, dtype=np.float64))
        count, paths = len(pts), len(self.paths)
        # (P * M, 2): all points for path 0, then for path 1, ...
        along, across = self.project_pairs(np.repeat(self.path_number, count), np.tile(pts, (paths, 1)))
        return along.reshape(paths, count), across.reshape(paths, count)

    def project_pairs(self, path_index: np.ndarray, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Q,) arc lengths and lateral offsets of each point ``xy_m[q]`` (Q, 2) on its own path ``path_index[q]``:
        ``project(paths[path_index[q]], xy_m[q])`` for every q (a pool of worlds asks for a different set of
        (path, box) pairs in every world)."""
        _, vertex = self.tree.query(np.column_stack([xy_m, _PATH_SEPARATION_M * path_index]))
        start, last = self.point_start[path_index], self.last_segment[path_index]
        vertex = vertex - start  # each path's own numbering
        local = np.stack([np.maximum(vertex - 1, 0), np.minimum(vertex, last)], axis=1)  # (Q, 2); vertex <= last + 1
        return _project(self.points, self.s, local, local + start[:, None], last[:, None], xy_m)


def _complex(real: np.ndarray, imag: np.ndarray) -> np.ndarray:
    """real + 1j * imag, exactly (the product 1j * inf would put a NaN in the real part)."""
    out = np.empty(np.shape(imag), dtype=np.complex128)
    out.real, out.imag = real, imag
    return out


def offset_polyline(points: np.ndarray, offset_m: float) -> np.ndarray:
    """(K, 2) polyline shifted ``offset_m`` to its left (negative: right) along per-vertex normals."""
    pts = np.asarray(points, dtype=np.float64)
    tangent = np.gradient(pts, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return pts + offset_m * np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
