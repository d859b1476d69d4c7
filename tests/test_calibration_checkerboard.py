"""Checkerboard calibration on synthetic views rendered through known cameras, and the CLI."""

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from bcssn_sim.cli.calibrate import configure
from calibration import (
    Calibration,
    Checkerboard,
    NotEnoughViewsError,
    PinholeCamera,
    compose_poses,
    look_at_rotation,
    unity_pose_to_extrinsics,
)
from calibration.checkerboard import calibrate
from calibration.synthetic import CheckerboardRenderer

# A webcam-like lens with strong barrel distortion; the principal point off-centre on purpose.
BENCH_K = np.array([[600.0, 0.0, 322.7], [0.0, 601.2, 237.4], [0.0, 0.0, 1.0]])
BENCH_DIST = np.array([-0.25, 0.08, 0.0005, -0.0008, 0.0])
BENCH_BOARD = Checkerboard(9, 6, 0.06)
BENCH_VIEWS = 16


def _orbit_poses(board: Checkerboard, count: int, distance_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Camera poses (R, T in the board frame) around the board: tilts of 20-50 degrees all round,
    distances distance_m to 1.45 distance_m, aimed a little off-centre so the board moves across
    the image (that is what separates the principal point from the poses)."""
    centre = board.corner_points().mean(axis=0)
    poses = []
    for i in range(count):
        azimuth = 2.0 * math.pi * i / count
        tilt = math.radians(20.0 + 15.0 * (i % 3))
        distance = distance_m * (1.0 + 0.15 * (i % 4))
        position = centre + distance * np.array(
            [math.cos(azimuth) * math.sin(tilt), math.sin(azimuth) * math.sin(tilt), -math.cos(tilt)]
        )
        aim = centre + distance_m * np.array([0.07 * math.cos(3 * azimuth), 0.05 * math.sin(2 * azimuth), 0.0])
        up = np.array([0.15 * math.sin(azimuth), -1.0, 0.0])  # board -y is "up" in the image
        poses.append((look_at_rotation(position, aim, up), position))
    return poses


def _rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(R_a.T @ R_b) - 1.0) / 2.0, -1.0, 1.0)))


@pytest.fixture(scope="module")
def bench_views() -> tuple[list[tuple[str, np.ndarray]], list[tuple[np.ndarray, np.ndarray]]]:
    """16 rendered views of a 9x6 board at 0.8-1.2 m, with their true poses."""
    renderer = CheckerboardRenderer(
        PinholeCamera(BENCH_K, (640, 480), BENCH_DIST), BENCH_BOARD, supersample=3, blur_sigma_px=0.8
    )
    poses = _orbit_poses(BENCH_BOARD, BENCH_VIEWS, 0.8)
    images = [(f"view_{i:02d}.png", renderer.render(R, T)) for i, (R, T) in enumerate(poses)]
    return images, poses


@pytest.fixture(scope="module")
def bench_calibration(bench_views) -> Calibration:
    images, _ = bench_views
    blank = np.full((480, 640), 128, np.uint8)
    return calibrate(images[:8] + [("blank.png", blank), ("unreadable.png", None)] + images[8:], BENCH_BOARD)


def test_recovers_intrinsics_within_one_percent(bench_calibration: Calibration) -> None:
    relative = np.abs(bench_calibration.K - BENCH_K) / BENCH_K[0, 0]
    assert relative.max() < 0.01, bench_calibration.K
    assert bench_calibration.rms_px < 0.2
    assert bench_calibration.image_size == (640, 480)


def test_recovers_each_view_pose(bench_calibration: Calibration, bench_views) -> None:
    _, poses = bench_views
    assert [v.image for v in bench_calibration.views] == [f"view_{i:02d}.png" for i in range(BENCH_VIEWS)]
    for view, (R, T) in zip(bench_calibration.views, poses, strict=True):
        assert _rotation_error_deg(view.R, R) < 0.2, view.image
        assert np.linalg.norm(view.T - T) < 0.01, view.image
        assert view.rms_px < 0.3


def test_skips_images_without_a_board_and_says_why(bench_calibration: Calibration) -> None:
    reasons = {s.image: s.reason for s in bench_calibration.skipped}
    assert reasons == {"blank.png": "no 9x6 checkerboard found", "unreadable.png": "not a readable image"}


def test_skips_an_image_of_another_size(bench_views) -> None:
    images, _ = bench_views
    small = ("small.png", cv2.resize(images[0][1], (320, 240)))
    calibration = calibrate(images[:4] + [small], BENCH_BOARD)
    assert [(s.image, s.reason) for s in calibration.skipped] == [("small.png", "size 320x240 differs from 640x480")]


def test_too_few_views_is_a_typed_error(bench_views) -> None:
    images, _ = bench_views
    with pytest.raises(NotEnoughViewsError) as raised:
        calibrate(images[:2] + [("blank.png", np.zeros((480, 640), np.uint8))], BENCH_BOARD)
    assert (raised.value.usable, raised.value.needed, raised.value.skipped) == (2, 3, ["blank.png"])


@pytest.mark.slow
def test_ground_point_20m_ahead_of_a_car_camera() -> None:
    """A 1280x720 car camera 1.5 m up, pitched 2 degrees down. Intrinsics from 12 views of a large
    board (11x8, 0.2 m squares, 3-4.5 m away); extrinsics from one more view of the same board
    lying on the road at a known place 4.6-6 m ahead, so pose and intrinsics are estimated together
    (as a workshop does it). Then ground points 10-20 m ahead are projected by the true camera and
    back-projected by the calibrated one."""
    K = np.array([[1000.0, 0.0, 641.7], [0.0, 1000.0, 357.8], [0.0, 0.0, 1.0]])
    lens = PinholeCamera(K, (1280, 720), np.array([-0.12, 0.03, 0.0003, -0.0004, 0.0]))
    board = Checkerboard(11, 8, 0.2)
    pitch = math.radians(2.0)
    R_mount, T_mount = unity_pose_to_extrinsics(
        np.array([0.0, 1.5, 0.0]), np.array([math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2)])
    )
    # Board on the road: its x to the car's right, its y towards the car, its z into the road.
    R_road = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    T_road = np.array([6.0, 1.0, 0.0])
    renderer = CheckerboardRenderer(lens, board, supersample=3, blur_sigma_px=0.8)
    images = [(f"wall_{i:02d}.png", renderer.render(R, T)) for i, (R, T) in enumerate(_orbit_poses(board, 12, 3.0))]
    images.append(("road.png", renderer.render(R_road.T @ R_mount, R_road.T @ (T_mount - T_road))))

    calibration = calibrate(images, board)
    road = calibration.view("road.png")
    R_camera, T_camera = compose_poses(R_road, T_road, road.R, road.T)  # camera -> board -> road
    calibrated = calibration.camera(R=R_camera, T=T_camera)

    ground = np.array([[20.0, 0.0, 0.0], [20.0, 3.0, 0.0], [20.0, -3.5, 0.0], [10.0, 1.0, 0.0]])
    pixels, in_front = lens.with_pose(R_mount, T_mount).world_to_pixel(ground)
    back, valid = calibrated.pixel_to_ground(pixels)
    assert in_front.all() and valid.all()
    errors_m = np.linalg.norm(back - ground, axis=1)
    assert errors_m.max() < 0.05, errors_m


def _write_pngs(directory: Path, images: list[tuple[str, np.ndarray]]) -> None:
    for name, image in images:
        assert cv2.imwrite(str(directory / name), image)


def test_cli_writes_the_json(tmp_path: Path, bench_views, capsys) -> None:
    images, _ = bench_views
    image_dir = tmp_path / "images"
    image_dir.mkdir()
    _write_pngs(image_dir, images[:10] + [("blank.png", np.full((480, 640), 255, np.uint8))])
    (image_dir / "notes.txt").write_text("not an image")
    out = tmp_path / "calib.json"
    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(
        ["--images", str(image_dir), "--board", "9x6", "--square", "0.06", "--out", str(out), "--no-progress"]
    )
    assert args.run(args) == 0

    document = json.loads(out.read_text())
    assert document["skipped"] == ["blank.png"]
    assert [v["image"] for v in document["views"]] == [name for name, _ in images[:10]]
    assert document["image_size"] == [640, 480]
    np.testing.assert_allclose(document["K"], BENCH_K, rtol=0.0, atol=0.01 * BENCH_K[0, 0])
    assert len(document["dist"]) == 5 and document["rms_px"] < 0.2
    summary = capsys.readouterr().out
    assert "views used: 10 of 11" in summary
    assert "skipped blank.png: no 9x6 checkerboard found" in summary


def test_cli_reports_a_bad_board_spec(tmp_path: Path, capsys) -> None:
    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(
        ["--images", str(tmp_path), "--board", "nine", "--square", "0.06", "--out", str(tmp_path / "c.json")]
    )
    assert args.run(args) == 1
    assert "COLSxROWS" in capsys.readouterr().err
