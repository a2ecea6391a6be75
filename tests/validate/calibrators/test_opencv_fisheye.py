"""opencv-fisheye (validate/calibrators/opencv_fisheye.py): cv2.fisheye.calibrate on the views
it accepts, the rejected ones listed."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.render.cameras import KannalaBrandtCamera
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.metrics.compare import projection_difference
from tests.synthetic import synthetic_views

KB = KannalaBrandtCamera(640, 480, 260.0, 258.0, 321.0, 238.0, -0.02, 0.003, -0.001, 0.0002)
"""A Kannala-Brandt camera whose image ends before 90 degrees (r = 320 px at about 70
degrees), so every corner is one cv2.fisheye can project."""


def _max_angle_deg(view, pose) -> float:
    points = view.object_points @ pose[:3, :3].T + pose[:3, 3]
    return float(np.degrees(np.arccos(points[:, 2] / np.linalg.norm(points, axis=1))).max())


def test_exact_corners_of_its_own_model_give_the_camera_back():
    views, _ = synthetic_views(12, camera=KB)
    result = backends.run("opencv-fisheye", CalibrationInput(views, 640, 480))
    assert result.status == "ok", result.reason
    # exact projections: OpenCV's LM converges to rounding (measured rms 5e-14 px)
    assert result.rms_px < 1e-9
    assert np.allclose(result.camera.params(), KB.params(), rtol=1e-8, atol=1e-10)
    assert projection_difference(result.camera, KB)["max"] < 1e-6
    # the views it left out are listed and named in the notes, the others all have poses
    assert set(result.poses) | set(result.dropped_views) == {v.id for v in views}
    for view_id in result.dropped_views:
        assert any(view_id in note for note in result.notes)


def test_on_the_papers_lens_every_view_past_90_degrees_is_rejected():
    views, poses = synthetic_views(25)
    result = backends.run("opencv-fisheye", CalibrationInput(views, 640, 480))
    assert result.status == "ok", result.reason
    beyond = [v.id for v in views if _max_angle_deg(v, poses[v.id]) > 90.0]
    assert beyond, "the pose seed should give views past 90 degrees"
    assert set(beyond) <= set(result.dropped_views)
    assert not set(beyond) & set(result.poses)


def test_too_few_accepted_views_is_a_failure_with_the_counts():
    views, _ = synthetic_views(2, camera=KB)
    result = backends.run("opencv-fisheye", CalibrationInput(views, 640, 480))
    assert result.status == "failed"
    assert "of 2 views" in result.reason and "at least 3" in result.reason


@pytest.mark.parametrize("loss", ["huber"])
def test_a_robust_loss_is_noted_as_not_applied(loss):
    views, _ = synthetic_views(6, camera=KB)
    result = backends.run("opencv-fisheye", CalibrationInput(views, 640, 480, loss=loss))
    assert result.status == "ok"
    assert any(f"--loss {loss} was not applied" in note for note in result.notes)


def _max_lifted_angle_deg(camera, view) -> float:
    rays, _ = camera.unproject(view.image_points)
    return float(np.degrees(np.arctan2(np.linalg.norm(rays[:, :2], axis=1), rays[:, 2])).max())


@pytest.mark.slow
def test_on_a_real_200_degree_lens_it_keeps_the_views_below_90_degrees():
    """BoofCV's photographs: OpenCV 5.1's own start (f = max(W, H) / 2) fails on them and the
    view search accepted 3 of the 25 boards sb finds; from the documented start (f = max(W, H)
    / pi) it keeps all but the 2 whose corners pass 90 degrees."""
    from tests.validate.detection import boofcv_photos as photos

    views = photos.views("sb")
    given = CalibrationInput(views, photos.WIDTH, photos.HEIGHT)
    fisheye = backends.run("opencv-fisheye", given)
    unified = {name: backends.run(name, given) for name in ("omnisynth", "opencv-omnidir")}
    assert fisheye.status == "ok", fisheye.reason
    assert all(r.status == "ok" for r in unified.values())
    # the target: at least 90 % of the views the unified calibrators use
    # (measured: 23 of omnisynth's 25, opencv-omnidir's 22)
    assert len(fisheye.poses) >= 0.9 * max(len(r.poses) for r in unified.values())
    # what it leaves out is what its model cannot fit: corners the unified camera lifts to 90
    # degrees or beyond (measured 90.9 and 91.5; omnisynth and opencv-omnidir differ by at
    # most 0.4 degrees on a corner of this set, so 89 leaves them a degree)
    camera = unified["omnisynth"].camera
    by_id = {v.id: v for v in views}
    assert fisheye.dropped_views
    for view_id in fisheye.dropped_views:
        assert _max_lifted_angle_deg(camera, by_id[view_id]) > 89.0, view_id
    # and its camera's centre is the unified one's (measured 0.5 px apart)
    assert np.hypot(fisheye.camera.cx - camera.u0, fisheye.camera.cy - camera.v0) < 2.0
