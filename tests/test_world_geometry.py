"""Polylines and the road network of the mock world."""

import numpy as np
import pytest

from model.polyline import PathBundle, make_path, pose_at, project
from world.roads import LANE_WIDTH_M, build_town, column_lanes


def test_project_inverts_pose_at_on_a_curve():
    angles = np.linspace(0.0, np.pi / 2, 200)
    path = make_path(np.stack([50.0 * np.sin(angles), 50.0 * (1 - np.cos(angles))], axis=1))
    s = np.array([0.0, 10.0, 40.0, 70.0])
    d = np.array([0.0, 1.5, -2.0, 0.7])
    xy, _ = pose_at(path, s, d)
    s_back, d_back = project(path, xy)
    np.testing.assert_allclose(s_back, s, atol=0.05)
    np.testing.assert_allclose(d_back, d, atol=0.01)


def test_project_extends_the_ends_straight():
    path = make_path(np.array([[0.0, 0.0], [10.0, 0.0]]))
    s, d = project(path, np.array([[-5.0, 1.0], [15.0, -2.0]]))
    np.testing.assert_allclose(s, [-5.0, 15.0])
    np.testing.assert_allclose(d, [1.0, -2.0])


def test_a_bundle_of_paths_gives_each_path_its_own_poses_and_projections_to_the_bit():
    rng = np.random.default_rng(3)
    paths = tuple(make_path(np.cumsum(rng.normal(size=(n, 2)), axis=0)) for n in (40, 300, 2))
    bundle = PathBundle.of(paths)
    index = rng.integers(0, len(paths), 200)
    s = rng.uniform(-20.0, 80.0, 200)
    # arc lengths exactly at vertices (searchsorted's ties), at either end and beyond to infinity
    s[:40] = np.concatenate([p.s for p in paths])[rng.integers(0, 342, 40)]
    s[40:44] = [np.inf, -np.inf, 0.0, 1e9]
    d = rng.normal(size=200)
    xy, yaw = bundle.pose_at(index, s, d)
    yaw_only = bundle.yaw_at(index, s)
    for k, path in enumerate(paths):
        own_xy, own_yaw = pose_at(path, s[index == k], d[index == k])
        assert np.array_equal(xy[index == k], own_xy, equal_nan=True) and np.array_equal(yaw[index == k], own_yaw)
        assert np.array_equal(yaw_only[index == k], own_yaw)
    points = rng.uniform(-30.0, 30.0, (50, 2))
    points[:10] = paths[1].points[rng.integers(0, 300, 10)]  # on a vertex: the nearest is at distance 0
    along, across = bundle.project(points)
    assert along.shape == across.shape == (3, 50)
    for k, path in enumerate(paths):
        own_along, own_across = project(path, points)
        assert np.array_equal(along[k], own_along) and np.array_equal(across[k], own_across)


def test_lanes_connect_to_their_successors_and_boundaries_are_a_lane_wide():
    town = build_town()
    for lane in town.lanes.values():
        for successor in lane.successors:
            np.testing.assert_allclose(lane.centerline[-1], town.lanes[successor].centerline[0])
        width = np.linalg.norm(lane.left_boundary - lane.right_boundary, axis=1)
        np.testing.assert_allclose(width, LANE_WIDTH_M, atol=1e-6)


def test_road_map_has_route_crosswalks_and_a_curve():
    town = build_town()
    road_map = town.road_map(column_lanes("E2"))
    assert all(lane in road_map.lane_ids for lane in road_map.route)
    assert len(road_map.crosswalks) == 4
    heading = town.column_path("E2").heading
    assert heading[-1] - heading[0] == pytest.approx(0.6, abs=0.01)  # the main road bends left


def test_the_main_road_crosses_the_side_road():
    town = build_town()
    east, north = town.column_path("E2"), town.column_path("N")
    (s,), (d,) = project(east, north.points[:1] * [1, 0] + [0, -5.25])
    assert abs(d) < 1e-6 and 0 < s < east.length_m
