"""The twin's reading of a board's errors from a calibration's residuals
(validate/photos/twin.py: board_errors): a board printed with known errors, seen in random
views and calibrated, gives them back; an ideal board gives none; the twin's spec carries
them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_types import PlacedTarget
from omnisynth.render.targets import Checkerboard
from omnisynth.render.targets.deformation import Deformation, deform, deformed_points, realise
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.calibrators.registry import run
from omnisynth.validate.photos.twin import board_errors, twin_spec
from omnisynth.validate.records import View

BOARD = Checkerboard("board", inner_corners=(6, 4), square_size=0.03, border=0.0)
CAMERA = UnifiedCamera(width=640, height=720, fu=760.0, fv=760.0, u0=320.0, v0=360.0,
                       xi=2.9, s=0.0, k1=0.4, k2=6.0, p1=0.0, p2=0.0)
"""BoofCV's 200-degree lens as omnisynth-free recovers it (rounded)."""
NOISE_PX = 0.05
"""Per-coordinate pixel noise of the synthetic corners (a good detector's)."""


def views_of(points: np.ndarray, count: int, rng: np.random.Generator
             ) -> tuple[list[View], dict[str, np.ndarray]]:
    """``count`` random views of the board 0.15-0.35 m away, tilted up to 40 degrees and up
    to 50 degrees off the axis, with NOISE_PX noise on the projected ``points``."""
    from scipy.spatial.transform import Rotation

    views, poses = [], {}
    centre = BOARD.object_points().mean(axis=0)
    while len(views) < count:
        tilt = Rotation.from_rotvec(rng.normal(0, 1, 3) * math.radians(25)).as_matrix()
        rot = tilt @ Rotation.from_rotvec([0, 0, rng.uniform(-0.4, 0.4)]).as_matrix()
        direction = Rotation.from_rotvec(np.r_[rng.normal(0, 0.5, 2), 0]).apply([0, 0, 1])
        t = direction * rng.uniform(0.15, 0.35) - rot @ centre
        cam = points @ rot.T + t
        uv, ok = CAMERA.project(cam)
        if not ok.all() or not CAMERA.in_image(uv, 10).all():
            continue
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot, t
        vid = f"{len(views)}.jpg"
        views.append(View(vid, BOARD.object_points(), uv + rng.normal(0, NOISE_PX, uv.shape)))
        poses[vid] = pose
    return views, poses


def calibrated(deformation: Deformation | None, seed: int):
    placed = PlacedTarget(BOARD, np.eye(4), deformation)
    views, _ = views_of(deformed_points(placed), 26, np.random.default_rng(seed))
    result = run("omnisynth-free", CalibrationInput(views, CAMERA.width, CAMERA.height))
    assert result.status == "ok"
    return board_errors(result, views, BOARD), placed


def test_a_printed_board_is_read_back_from_the_residuals():
    truth = Deformation(print_error_mm=0.1, print_stretch=0.003, stretch_deg=30.0, seed=4)
    errors, placed = calibrated(truth, seed=1)
    # the stretch: its axis to a few degrees, its size once the calibration's share is
    # put back (the gain is the linearised survival; 15 % covers the noise and the
    # linearisation at 0.3 %)
    assert (errors.stretch_deg - 30.0 + 90) % 180 - 90 == pytest.approx(0, abs=5)
    assert errors.stretch / errors.stretch_gain == pytest.approx(0.003, rel=0.15)
    # a survival through the linearised calibration, read back with the image-fixed field
    # (which takes back what the intrinsics took): at most 1, to the linearisation (5 %)
    assert 0.0 < errors.stretch_gain < 1.05
    # the print error: the RMS of this realisation's offsets at the corners (one draw of 24
    # corners; the estimator removes noise and the affine part: 25 %)
    real = realise(BOARD, truth)
    flat = BOARD.object_points()[:, :2]
    drawn = deform(real, flat)[:, :2] - flat - (flat - real.centre) @ real.stretch.T
    drawn -= drawn.mean(axis=0)
    assert errors.print_error_mm == pytest.approx(
        np.sqrt(np.mean(np.sum(drawn ** 2, axis=1))) * 1e3, rel=0.25)
    assert errors.sigma_px == pytest.approx(NOISE_PX, rel=0.15)
    table = errors.deformation(seed=9)
    assert table["seed"] == 9 and table["stretch_deg"] == pytest.approx(errors.stretch_deg,
                                                                         abs=1e-3)


def test_an_ideal_board_reads_as_noise():
    errors, _ = calibrated(None, seed=2)
    # noise alone: the shrunk estimates near zero (a 0.05 px noise over 26 views leaves
    # common offsets of about 0.05 px / sqrt(26) ~ 0.01 px ~ 5 um; the shrinkage takes it off)
    assert errors.print_error_mm < 0.015
    assert errors.stretch / errors.stretch_gain < 5e-4
    assert errors.sigma_px == pytest.approx(NOISE_PX, rel=0.15)
    assert errors.share(errors.common_signal) < 0.05


def test_the_twin_spec_renders_the_deformation():
    table = {"print_error_mm": 0.05, "print_stretch": 0.002, "stretch_deg": -80.0,
             "bend_mm": 0.3, "seed": 0}
    poses = {"a.jpg": np.array([[1, 0, 0, -0.07], [0, 1, 0, -0.05], [0, 0, 1, 0.3],
                                [0, 0, 0, 1.0]])}
    spec = parse_spec(twin_spec(CAMERA, BOARD, poses, ["a.jpg"], 1, 0, table))
    assert spec.targets[0].deformation == Deformation(**table)
    plain = parse_spec(twin_spec(CAMERA, BOARD, poses, ["a.jpg"], 1, 0))
    assert plain.targets[0].deformation is None
