"""Oriented-box collisions and l5kit's front / side / rear rule; counted once per agent per episode."""

import numpy as np
import pytest

from unity_protocol.messages import CollisionType
from world.collisions import box_corners, boxes_overlap, classify_collision, detect_collisions, segment_length_inside

CAR = np.array([4.5, 1.9])


def _classify(ego_yaw: float, other_xy: tuple[float, float], other_yaw: float) -> list:
    return detect_collisions(np.zeros(2), ego_yaw, CAR, np.array([other_xy]), np.array([other_yaw]), np.array([CAR]))


@pytest.mark.parametrize(
    ("offset", "other_yaw", "expected"),
    [
        ((4.2, 0.3), 0.0, CollisionType.FRONT),  # rear-ending the car ahead
        ((-4.2, -0.2), 0.0, CollisionType.REAR),  # hit from behind
        ((0.5, 1.7), 0.1, CollisionType.SIDE),  # a car cutting in from the left
        ((-0.3, -2.9), np.pi / 2, CollisionType.SIDE),  # T-boned from the right
        ((3.0, 0.0), np.pi / 2, CollisionType.FRONT),  # driving into a crossing car's side
    ],
)
def test_classification_in_any_ego_heading(offset, other_yaw, expected):
    for ego_yaw in (0.0, 0.7, -2.5):
        c, s = np.cos(ego_yaw), np.sin(ego_yaw)
        world_xy = (c * offset[0] - s * offset[1], s * offset[0] + c * offset[1])
        assert _classify(ego_yaw, world_xy, ego_yaw + other_yaw) == [(0, expected)]


def test_separated_boxes_do_not_collide_even_when_their_circles_do():
    assert _classify(0.0, (0.0, 2.0), 0.0) == []  # side by side, 0.1 m apart
    diagonal = box_corners(np.array([3.8, 2.8]), np.pi / 4, CAR)  # centres 4.72 m apart, diagonals 4.88 m
    assert not boxes_overlap(box_corners(np.zeros(2), 0.0, CAR), diagonal)


def test_segment_length_inside_a_box():
    square = box_corners(np.zeros(2), 0.0, np.array([2.0, 2.0]))
    assert segment_length_inside(np.array([-3.0, 0.0]), np.array([3.0, 0.0]), square) == pytest.approx(2.0)
    assert segment_length_inside(np.array([-3.0, 5.0]), np.array([3.0, 5.0]), square) == 0.0
    assert segment_length_inside(np.array([0.5, 0.0]), np.array([3.0, 0.0]), square) == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("centre", "expected"),
    [
        ((1.5, 1.15), CollisionType.SIDE),  # 2.25 m of the left side inside, 0.8 m of the front
        ((2.5, 0.5), CollisionType.FRONT),  # 1.45 m of the front inside, 1.25 m of the left side
    ],
)
def test_classify_picks_the_longest_overlapping_side(centre, expected):
    ego = box_corners(np.zeros(2), 0.0, CAR)
    other = box_corners(np.array(centre), 0.0, np.array([3.0, 2.0]))  # over the ego's front-left corner
    assert classify_collision(ego, other) == expected


class CollisionLog:
    """Episode hooks that keep every collision event the observations report."""

    def __init__(self) -> None:
        self.events = []

    def start(self, world) -> None:
        self.events.extend(world.observation("t").collisions)

    def after_step(self, world) -> None:
        self.events.extend(world.observation("t").collisions)

    def finish(self, world) -> None:
        pass


def test_a_collision_is_counted_once_while_the_boxes_overlap():
    from model.planners.constant_velocity import ConstantVelocityPlanner
    from world.loop import run_local_episode
    from world.sim import MockWorld

    world = MockWorld()
    log = CollisionLog()
    metrics = run_local_episode(world, ConstantVelocityPlanner(), "lead_brake", seed=3, hooks=log)
    reported = log.events
    assert metrics.collisions[CollisionType.FRONT] == 1 and sum(metrics.collisions.values()) == 1
    assert len(reported) == 1 and reported[0].type == CollisionType.FRONT
    lead = world.scenario.agents[0]
    # the stopped lead stays inside the ego's box for many steps after the first contact (they pass through)
    assert reported[0].track_id == lead.track_id


def test_agents_already_counted_are_skipped_and_the_others_still_found():
    xy = np.array([[4.2, 0.3], [-4.2, -0.2], [30.0, 0.0]])  # ahead and behind overlap the ego, the third is far
    args = (np.zeros(2), 0.0, CAR, xy, np.zeros(3), np.tile(CAR, (3, 1)))
    assert detect_collisions(*args) == [(0, CollisionType.FRONT), (1, CollisionType.REAR)]
    assert detect_collisions(*args, skip=np.array([True, False, False])) == [(1, CollisionType.REAR)]
    assert detect_collisions(*args, skip=np.array([True, True, False])) == []
