"""The unified model against OpenCV's cv2.omnidir and against its own inverse."""

import math

import cv2
import numpy as np
import pytest

from omnisynth.render.cameras import ORIFL190, CameraParameterError, UnifiedCamera

DISTORTED = {
    "xi below 1": UnifiedCamera(width=640, height=480, fu=310.0, fv=305.0, s=1.5, u0=321.3,
                                v0=238.9, xi=0.7, k1=-0.21, k2=0.045, p1=0.0021, p2=-0.0013),
    "xi above 1": UnifiedCamera(width=640, height=480, fu=870.6, fv=868.34, s=-2.0, u0=327.37,
                                v0=231.87, xi=2.2, k1=-0.12, k2=0.03, p1=-0.0015, p2=0.0022),
}


def random_points(n: int, seed: int, max_theta: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, max_theta, n)
    phi = rng.uniform(0.0, 2 * math.pi, n)
    dist = rng.uniform(0.2, 10.0, n)
    return dist[:, None] * np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


@pytest.mark.parametrize("name", DISTORTED)
def test_project_matches_opencv(name):
    cam = DISTORTED[name]
    pts = random_points(5000, 1, min(cam.max_theta, math.radians(80)) - 1e-3)
    uv, valid = cam.project(pts)
    assert valid.all()
    ref, _ = cv2.omnidir.projectPoints(pts.reshape(-1, 1, 3), np.zeros((1, 3)), np.zeros((1, 3)),
                                       cam.K, cam.xi, cam.D.reshape(1, 4))
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-6


@pytest.mark.parametrize("name", DISTORTED)
def test_unproject_matches_opencv_undistort(name):
    cam = DISTORTED[name]
    # OpenCV returns X/Z, Y/Z of the lifted ray, so only rays in front of the camera compare
    pts = random_points(5000, 2, math.radians(75))
    uv, valid = cam.project(pts)
    rays, ok = cam.unproject(uv[valid])
    assert ok.all()
    ref = cv2.omnidir.undistortPoints(uv[valid].reshape(-1, 1, 2), cam.K, cam.D.reshape(1, 4),
                                      np.array([[cam.xi]]), np.eye(3)).reshape(-1, 2)
    assert np.abs(rays[:, :2] / rays[:, 2:3] - ref).max() < 1e-6
    # and the lifted rays are the original directions
    unit = pts[valid] / np.linalg.norm(pts[valid], axis=1, keepdims=True)
    assert np.abs(rays - unit).max() < 1e-9


@pytest.mark.parametrize("cam", [ORIFL190, *DISTORTED.values()], ids=["orifl190", *DISTORTED])
def test_unproject_then_project_returns_every_valid_pixel(cam):
    grid = cam.pixel_grid().reshape(-1, 2)
    rays, valid = cam.unproject(grid)
    assert valid.sum() > 0.5 * len(grid)
    back, ok = cam.project(rays[valid])
    assert ok.all()
    assert np.abs(back - grid[valid]).max() < 1e-4


def test_rays_are_unit_and_reach_beyond_90_degrees():
    rays, valid = ORIFL190.unproject(ORIFL190.pixel_grid().reshape(-1, 2))
    assert np.abs(np.linalg.norm(rays[valid], axis=1) - 1).max() < 1e-12
    assert (rays[valid, 2] < 0).any()  # some pixels look backwards: a field of view > 180 deg
    assert math.degrees(ORIFL190.field_of_view()) > 190


def test_points_beyond_the_fold_are_invalid():
    xi = ORIFL190.xi
    fold = math.acos(-1 / xi)  # 110.1 degrees for xi = 2.916
    inside = np.array([[math.sin(fold - 1e-3), 0, math.cos(fold - 1e-3)]])
    beyond = np.array([[math.sin(t), 0, math.cos(t)] for t in (fold + 1e-3, 2.5, math.pi)])
    assert ORIFL190.project(inside)[1].all()
    uv, valid = ORIFL190.project(beyond)
    assert not valid.any() and np.isnan(uv).all()
    # the fold is where r(theta) stops growing: r is largest there
    thetas = np.linspace(0, math.pi * 0.95, 2000)
    assert abs(thetas[np.argmax(ORIFL190.radius(thetas))] - fold) < 2e-3


def test_pixels_outside_the_image_circle_do_not_lift():
    r_max = ORIFL190.image_circle_normalised_radius  # 1 / sqrt(xi^2 - 1)
    u_in = ORIFL190.u0 + ORIFL190.fu * r_max * 0.999
    u_out = ORIFL190.u0 + ORIFL190.fu * r_max * 1.001
    _, valid = ORIFL190.unproject(np.array([[u_in, ORIFL190.v0], [u_out, ORIFL190.v0]]))
    assert valid.tolist() == [True, False]


def test_pinhole_at_xi_zero():
    cam = UnifiedCamera(width=100, height=80, fu=50, fv=60, u0=49.5, v0=39.5, xi=0.0)
    uv, valid = cam.project(np.array([[0.1, -0.2, 2.0], [0.0, 0.0, -1.0]]))
    assert valid.tolist() == [True, False]
    assert np.allclose(uv[0], [49.5 + 50 * 0.05, 39.5 - 60 * 0.1])


@pytest.mark.parametrize(("field", "value", "message"), [
    ("fu", -1.0, "camera.fu: focal length must be > 0"),
    ("fv", 0.0, "camera.fv: focal length must be > 0"),
    ("xi", -0.1, "camera.xi: must be >= 0"),
    ("k1", float("nan"), "camera.k1: must be a finite number"),
    ("width", 0, r"camera.width: must be an integer in \[1, 65536\]"),
    ("u0", "abc", "camera.u0: expected a number"),
])
def test_bad_parameters_are_refused_by_name(field, value, message):
    params = ORIFL190.to_dict() | {field: value}
    with pytest.raises(CameraParameterError, match=message.replace(".", r"\.")):
        UnifiedCamera(**params)


def test_unknown_and_missing_keys():
    with pytest.raises(CameraParameterError, match="unknown key.*focal"):
        UnifiedCamera.from_dict(ORIFL190.to_dict() | {"focal": 1.0})
    data = ORIFL190.to_dict()
    del data["xi"]
    with pytest.raises(CameraParameterError, match="missing required key.*xi"):
        UnifiedCamera.from_dict(data)


def test_opencv_and_kalibr_round_trips():
    cam = DISTORTED["xi above 1"].with_params({"s": 0.0})
    cv = cam.to_opencv()
    assert UnifiedCamera.from_opencv(cv["K"], cv["D"], cv["xi"], 640, 480) == cam
    kalibr = cam.to_kalibr()
    assert kalibr["intrinsics"] == [cam.xi, cam.fu, cam.fv, cam.u0, cam.v0]
    assert UnifiedCamera.from_kalibr(kalibr) == cam
    with pytest.raises(CameraParameterError, match="camera.s: Kalibr"):
        DISTORTED["xi above 1"].to_kalibr()


def test_ucm_conversion_projects_like_basalt_ucm():
    """basalt's ucm: u = fx x / (alpha d + (1 - alpha) z) + cx, d = |X| (Usenko et al. 2018)."""
    ucm = ORIFL190.to_ucm()["intrinsics"]
    pts = random_points(1000, 3, math.radians(100))
    d = np.linalg.norm(pts, axis=1)
    denom = ucm["alpha"] * d + (1 - ucm["alpha"]) * pts[:, 2]
    ref = np.stack([ucm["fx"] * pts[:, 0] / denom + ucm["cx"],
                    ucm["fy"] * pts[:, 1] / denom + ucm["cy"]], axis=1)
    uv, valid = ORIFL190.project(pts)
    assert valid.all() and np.abs(uv - ref).max() < 1e-9
    back = UnifiedCamera.from_ucm(**ucm, width=640, height=480)
    assert np.allclose(back.params(), ORIFL190.params(), rtol=1e-12)


def test_scaled_camera_keeps_the_pixel_centre_convention():
    half = ORIFL190.scaled(320, 240)
    pts = random_points(100, 4, math.radians(60))
    full_uv = ORIFL190.project(pts)[0]
    half_uv = half.project(pts)[0]
    assert np.allclose((full_uv + 0.5) / 2 - 0.5, half_uv, atol=1e-9)
