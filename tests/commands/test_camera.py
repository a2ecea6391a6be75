"""``omnisynth camera show`` (issue 21, item 4): the field of view over the image circle, not
over the whole image rectangle with the black corners outside the circle; each file labelled
with what it holds; an OpenCV stereo pair's cameras chosen with --camera."""

from __future__ import annotations

import math
import re

import cv2
import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.commands.camera import circle_field_of_view
from omnisynth.core.geometry import rodrigues
from omnisynth.render.cameras import KannalaBrandtCamera, PinholeRadtan8Camera, UnifiedCamera
from omnisynth.render.cameras.unified import ORIFL190
from omnisynth.validate.models.camera_files import write_camera_file

CIRCLE_DEG = 190.0
"""The circular fisheye's field of view: its circle, 500 px in radius, fits the 1000x1000
image; the corners outside it are black, though its Kannala-Brandt model lifts them."""
FISHEYE = KannalaBrandtCamera(1000, 1000, 500.0 / math.radians(CIRCLE_DEG / 2),
                              500.0 / math.radians(CIRCLE_DEG / 2), 499.5, 499.5,
                              0.0, 0.0, 0.0, 0.0)  # equidistant: r = f theta


def _show(capsys, path, *flags: str) -> str:
    assert main(["camera", "show", str(path), *flags]) == 0
    return capsys.readouterr().out


def _degrees(line: str, text: str) -> float:
    match = re.search(rf"^{re.escape(line)}: ([0-9.]+) degrees", text, flags=re.M)
    assert match, text
    return float(match.group(1))


def test_the_field_of_view_of_a_circular_fisheye_is_its_circles_not_its_corners(tmp_path,
                                                                                 capsys):
    path = write_camera_file(tmp_path / "fisheye.yaml", "opencv", FISHEYE)
    out = _show(capsys, path)
    # the grid (every 2nd pixel) reaches 499.5 px of the 500: 189.8 degrees
    assert _degrees("field of view", out) == pytest.approx(CIRCLE_DEG, abs=0.3)
    assert "degrees over the image circle" in out
    assert "the largest circle about the principal point (499.5, 499.5) inside the image, " \
           "radius 500.0 px" in out
    # the corners, 707 px off the centre, would say 269 degrees: given apart, named as such
    corner = 2 * math.degrees(math.hypot(499.5, 499.5) / FISHEYE.fx)
    assert _degrees("field of view over the whole image", out) == pytest.approx(corner, abs=0.3)
    assert "corners included" in out


def test_a_model_that_bounds_its_circle_is_measured_over_it():
    # the paper's lens: its valid region is the circle, cut by the image's top and bottom
    fov = circle_field_of_view(ORIFL190)
    assert fov.circle_deg == fov.whole_deg == pytest.approx(ORIFL190.seen_field_of_view()[0],
                                                            abs=1e-9)
    assert fov.over == "the pixels the model lifts, cut by the image's edges"
    # a circle wholly inside the image (xi 2.9 at half the focal length)
    small = UnifiedCamera(width=640, height=480, fu=435.3, fv=434.2, u0=319.5, v0=239.5,
                          xi=2.916)
    fov = circle_field_of_view(small)
    assert fov.over == "the pixels the model lifts, wholly inside the image"
    assert fov.circle_deg == fov.whole_deg == pytest.approx(small.seen_field_of_view()[0],
                                                            abs=1e-9)
    # the pixel grid stops short of the fold, where the angle grows fastest (220.1 degrees)
    assert fov.circle_deg == pytest.approx(2 * math.degrees(small.max_theta), abs=1.0)


def test_a_pinhole_is_measured_over_its_inscribed_circle_and_its_whole_image():
    pinhole = PinholeRadtan8Camera(640, 480, 400.0, 400.0, 319.5, 239.5, *[0.0] * 8)
    fov = circle_field_of_view(pinhole)
    assert fov.circle_deg == pytest.approx(2 * math.degrees(math.atan(239.5 / 400.0)), abs=0.2)
    assert fov.whole_deg == pytest.approx(
        2 * math.degrees(math.atan(math.hypot(319.5, 239.5) / 400.0)), abs=0.2)


LABELS = [
    (FISHEYE, "opencv", "holds: K, D (Kannala-Brandt k1..k4), no xi: cv2.fisheye's model"),
    (ORIFL190, "opencv", "holds: K, D (k1, k2, p1, p2), xi: cv2.omnidir's unified model"),
    (PinholeRadtan8Camera(640, 480, 400.0, 400.0, 319.5, 239.5, -0.2, 0.05, 1e-4, 1e-4, 0.01,
                          0.0, 0.0, 0.0),
     "opencv-xml", "holds: K, D (k1, k2, p1, p2, k3), no xi: cv2.calibrateCamera's pinhole"),
    (FISHEYE, "kalibr", "holds: camera_model pinhole, distortion_model equidistant: intrinsics "
                        "[fu, fv, pu, pv], distortion_coeffs [k1, k2, k3, k4]"),
    (FISHEYE, "basalt", "holds: camera_type kb4: intrinsics fx, fy, cx, cy, k1, k2, k3, k4"),
    (FISHEYE, "camodocal", "holds: model_type KANNALA_BRANDT: projection_parameters k2, k3, k4, "
                           "k5, mu, mv, u0, v0"),
    (FISHEYE, "json", "holds: model kb4: fx, fy, cx, cy, k1, k2, k3, k4"),
]


@pytest.mark.parametrize(("camera", "fmt", "label"), LABELS,
                         ids=[f"{c.MODEL}-{f}" for c, f, _ in LABELS])
def test_each_file_is_labelled_with_what_it_holds(camera, fmt, label, tmp_path, capsys):
    suffix = {"opencv-xml": ".xml", "basalt": ".json", "json": ".json"}.get(fmt, ".yaml")
    path = write_camera_file(tmp_path / f"camera{suffix}", fmt, camera)
    out = _show(capsys, path)
    assert f"\n{label}\n" in out
    assert "(K, D, xi)" not in out  # the format's old label, whatever the file held


def test_an_opencv_stereo_pair_is_shown_camera_by_camera(tmp_path, capsys):
    path = tmp_path / "stereo.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    k = np.array([[286.2, 0.0, 421.6], [0.0, 285.9, 402.3], [0.0, 0.0, 1.0]])
    d = np.array([[-0.0089, 0.0461, -0.0433, 0.0081]])
    for key, value in (("K1", k), ("D1", d), ("K2", k), ("D2", d),
                       ("R", rodrigues(np.array([0.0, 0.01, 0.0]))),
                       ("T", np.array([[-0.064], [0.0], [0.0]]))):
        fs.write(key, value)
    fs.release()
    out = _show(capsys, path, "--camera", "2", "--size", "848x800")
    assert "camera: right (the file also holds left (or 1))" in out
    assert "holds: K2, D2 (Kannala-Brandt k1..k4), no xi: cv2.fisheye's model; pair pose R, T" \
        in out
    assert "image size: 848x800 (from --size)" in out
    assert re.search(r"pose in the left frame: translation \[0\.06\d*, 0, 0\.000\d*\] m", out)
    assert "camera: left (the file also holds right (or 2))" in _show(
        capsys, path, "--camera", "left", "--size", "848x800")
