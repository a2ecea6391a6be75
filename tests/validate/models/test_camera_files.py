"""Camera files (validate/models/camera_files) and conversions between models
(validate/models/conversion):

* every format x every model it holds: written, read back, the same parameters exactly;
* files as each tool writes them (parameter names and order from its source, cited in each
  format module) project as OpenCV (cv2.omnidir, cv2.fisheye, cv2.projectPoints) or the
  tool's closed form does, within 1e-9 px;
* several cameras: Kalibr and basalt chosen by name, poses carried between them;
* camodocal (``%YAML:1.0``, upper-case model_type, the k2..k5 / mu mv mapping), mrcal
  (a Python literal, never evaluated; OPENCV4/5/8; other lens models but the splined one
  refused by name);
* conversions: exact closed forms, and a fitted result that does not depend on its start;
* ``omnisynth camera show`` / ``convert``, and bad files as one-line errors;
* read_result (every command's --result / --calibration / --camera) takes every format,
  converting to the unified model within 0.5 px.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from omnisynth.commands import main
from omnisynth.core.geometry import invert, rigid, rodrigues
from omnisynth.render.cameras import (
    MODELS,
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    PinholeRadtan8Camera,
    UcmCamera,
    UnifiedCamera,
)
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models import camera_files
from omnisynth.validate.models.camera_files import (
    FORMATS,
    read_camera_file,
    write_camera_file,
)
from omnisynth.validate.models.conversion import convert
from omnisynth.validate.models.results import read_calibration, read_result

# ---------------------------------------------------------------------------------------------
# Cameras: one or more per model (realistic values; the distorted Mei camera of the brief)
# ---------------------------------------------------------------------------------------------

MEI = UnifiedCamera(width=640, height=480, fu=740.2, fv=738.9, u0=321.4, v0=238.2, xi=1.7,
                    k1=-0.2, k2=0.05, p1=1e-4, p2=-1e-4)
CAMERAS = {
    "omnidir": MEI,
    "omnidir-skew": dataclasses.replace(MEI, s=0.8),
    "pinhole-radtan": UnifiedCamera(width=752, height=480, fu=458.654, fv=457.296, u0=367.215,
                                    v0=248.375, xi=0.0, k1=-0.28340811, k2=0.07395907,
                                    p1=0.00019359, p2=1.76187114e-05),  # EuRoC cam0
    "pinhole": UnifiedCamera(width=752, height=480, fu=458.654, fv=457.296, u0=367.215,
                             v0=248.375, xi=0.0),
    "ucm": UcmCamera(640, 480, 258.3, 257.6, 318.2, 241.1, 0.62),
    "ds": DoubleSphereCamera(752, 480, 349.7560023050409, 348.72454229977037,
                             365.89440762590149, 249.32995565708704, -0.2409573942178872,
                             0.566996899163044),  # basalt's data/euroc_ds_calib.json cam0
    "eucm": EucmCamera(752, 480, 460.76484651566468, 459.4051018049483, 365.8937161309615,
                       249.33499869752445, 0.5903365915227143, 1.127468196965374),
    "kb4": KannalaBrandtCamera(640, 480, 190.4, 190.1, 319.4, 241.2, 0.0083, 0.0012, -0.0004,
                               0.00003),
    "radtan5": PinholeRadtan8Camera(752, 480, 458.654, 457.296, 367.215, 248.375, -0.2834,
                                    0.0739, 1.9e-4, 1.8e-5, 0.0012),
    "radtan8": PinholeRadtan8Camera(640, 480, 220.6, 220.9, 319.6, 239.8, 0.4791613797,
                                    0.0266824914, 4.398264387e-05, -1.180073913e-05,
                                    8.959722542e-05, 0.7666912469, 0.09633561231,
                                    0.001407513313),  # mrcal's OPENCV8 example, scaled
}
HOLDS = {  # which formats hold which camera as it is (the rest must be converted first)
    "kalibr": {"omnidir", "pinhole-radtan", "pinhole", "ds", "eucm", "kb4"},
    "opencv": {"omnidir", "omnidir-skew", "pinhole-radtan", "pinhole", "kb4", "radtan5",
               "radtan8"},
    "opencv-xml": {"omnidir", "omnidir-skew", "pinhole-radtan", "pinhole", "kb4", "radtan5",
                   "radtan8"},
    "basalt": {"pinhole", "ucm", "ds", "eucm", "kb4"},
    "camodocal": {"omnidir", "pinhole-radtan", "pinhole", "kb4"},
    "mrcal": {"pinhole-radtan", "pinhole", "radtan5", "radtan8"},
    "json": set(CAMERAS),
}
SUFFIX = {"kalibr": ".yaml", "opencv": ".yaml", "opencv-xml": ".xml", "basalt": ".json",
          "camodocal": ".yaml", "mrcal": ".cameramodel", "json": ".json"}


def _exactly(a, b):
    assert type(a) is type(b)
    assert a.size == b.size
    assert a.params().tolist() == b.params().tolist()  # bit for bit


# ---------------------------------------------------------------------------------------------
# 1. Round trips: every format x every model it holds
# ---------------------------------------------------------------------------------------------


def test_the_registry_of_formats_and_what_each_holds():
    assert set(FORMATS) == set(HOLDS)
    for name, fmt in FORMATS.items():
        held = {c for c, cam in CAMERAS.items() if fmt.holds(cam) is None}
        assert held == HOLDS[name], name
        for model, _ in fmt.targets:
            assert model in MODELS
    assert HOLDS["json"] >= {c for c in CAMERAS if CAMERAS[c].MODEL in MODELS}


@pytest.mark.parametrize(("fmt", "key"), [(f, c) for f in HOLDS for c in sorted(HOLDS[f])])
def test_written_then_read_gives_the_same_parameters_exactly(fmt, key, tmp_path):
    camera = CAMERAS[key]
    path = tmp_path / f"camera{SUFFIX[fmt]}"
    write_camera_file(path, fmt, camera)
    cf = read_camera_file(path)
    assert cf.format == fmt
    named = cf.camera()
    _exactly(named.camera, camera)
    assert named.stated_size == camera.size
    write_camera_file(tmp_path / f"again{SUFFIX[fmt]}", fmt, cf)  # and once more, unchanged
    assert (tmp_path / f"again{SUFFIX[fmt]}").read_text() == path.read_text()


@pytest.mark.parametrize("fmt", sorted(HOLDS))
def test_a_format_refuses_a_model_it_cannot_hold_by_name(fmt, tmp_path):
    for key in sorted(set(CAMERAS) - HOLDS[fmt]):
        with pytest.raises(ValidationError, match=r"^cam0: "):
            write_camera_file(tmp_path / "x", fmt, CAMERAS[key])
    assert not (tmp_path / "x").exists()


def test_kalibr_writes_floats_as_floats_and_the_resolution_as_ints(tmp_path):
    camera = UnifiedCamera(width=640, height=480, fu=800.0, fv=800.0, u0=320.0, v0=240.0,
                           xi=1.0)
    path = write_camera_file(tmp_path / "chain.yaml", "kalibr", camera)
    data = yaml.safe_load(path.read_text())["cam0"]
    assert data["camera_model"] == "omni" and data["distortion_model"] == "radtan"
    assert all(type(v) is float for v in data["intrinsics"] + data["distortion_coeffs"])
    assert data["resolution"] == [640, 480] and all(type(v) is int for v in data["resolution"])
    assert "intrinsics: [1.0, 800.0, 800.0, 320.0, 240.0]" in path.read_text()


# ---------------------------------------------------------------------------------------------
# 2. Files as each tool writes them project as OpenCV / the closed forms do (1e-9 px)
# ---------------------------------------------------------------------------------------------

PX = 1e-9  # the same float64 formula: rounding only (measured ~1e-13 px)


def _points(max_deg: float, n: int = 2000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, math.radians(max_deg), n)
    phi = rng.uniform(0.0, 2 * math.pi, n)
    dist = np.exp(rng.uniform(math.log(0.1), math.log(20.0), n))
    return dist[:, None] * np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                                     np.cos(theta)], axis=1)


def _ours(path: Path, camera: str | None = None, size=None) -> np.ndarray:
    return read_camera_file(path, camera=camera, size=size).camera(camera).camera


def _project(camera, points):
    uv, ok = camera.project(points)
    assert ok.all()
    return uv


def _cv_omnidir(points, K, xi, D):
    uv, _ = cv2.omnidir.projectPoints(points.reshape(-1, 1, 3), np.zeros((1, 3)),
                                      np.zeros((1, 3)), np.asarray(K, float), xi,
                                      np.asarray(D, float).reshape(1, 4))
    return uv.reshape(-1, 2)


def _cv_fisheye(points, K, D):
    uv, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                      np.asarray(K, float), np.asarray(D, float))
    return uv.reshape(-1, 2)


def _cv_pinhole(points, K, D):
    uv, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                              np.asarray(K, float), np.asarray(D, float))
    return uv.reshape(-1, 2)


def _k(fx, fy, cx, cy, s=0.0):
    return [[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]


def _ds_closed_form(points, fx, fy, cx, cy, xi, alpha):
    """Kalibr DoubleSphereProjection.hpp / basalt: k = xi d1 + z, norm = alpha d2 +
    (1 - alpha) k."""
    x, y, z = points.T
    d1 = np.linalg.norm(points, axis=1)
    k = xi * d1 + z
    norm = alpha * np.sqrt(x * x + y * y + k * k) + (1 - alpha) * k
    return np.stack([fx * x / norm + cx, fy * y / norm + cy], axis=1)


def _eucm_closed_form(points, fx, fy, cx, cy, alpha, beta):
    """basalt extended_camera.hpp: rho = sqrt(beta r^2 + z^2), norm = alpha rho + (1-alpha) z."""
    x, y, z = points.T
    norm = alpha * np.sqrt(beta * (x * x + y * y) + z * z) + (1 - alpha) * z
    return np.stack([fx * x / norm + cx, fy * y / norm + cy], axis=1)


def _ucm_closed_form(points, fx, fy, cx, cy, alpha):
    """basalt unified_camera.hpp: fx x / (alpha d + (1 - alpha) z) + cx."""
    x, y, z = points.T
    norm = alpha * np.linalg.norm(points, axis=1) + (1 - alpha) * z
    return np.stack([fx * x / norm + cx, fy * y / norm + cy], axis=1)


KALIBR_OMNI = """\
cam0:
  camera_model: omni
  intrinsics: [1.7, 740.2, 738.9, 321.4, 238.2]
  distortion_model: radtan
  distortion_coeffs: [-0.2, 0.05, 0.0001, -0.0001]
  resolution: [640, 480]
  rostopic: /cam0/image_raw
"""
KALIBR_PINHOLE_RADTAN = """\
cam0:
  camera_model: pinhole
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  distortion_model: radtan
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  resolution: [752, 480]
"""
KALIBR_EQUI = """\
cam0:
  camera_model: pinhole
  intrinsics: [190.4, 190.1, 319.4, 241.2]
  distortion_model: equidistant
  distortion_coeffs: [0.0083, 0.0012, -0.0004, 3.0e-05]
  resolution: [640, 480]
"""
KALIBR_DS = """\
cam0:
  camera_model: ds
  intrinsics: [-0.2409573942178872, 0.566996899163044, 349.7560023050409, 348.72454229977037,
    365.89440762590149, 249.32995565708704]
  distortion_model: none
  distortion_coeffs: []
  resolution: [752, 480]
"""
KALIBR_EUCM = """\
cam0:
  camera_model: eucm
  intrinsics: [0.5903365915227143, 1.127468196965374, 460.76484651566468, 459.4051018049483,
    365.8937161309615, 249.33499869752445]
  distortion_model: none
  distortion_coeffs: []
  resolution: [752, 480]
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_kalibr_files_project_as_opencv_and_kalibrs_formulas(tmp_path):
    pts = _points(80)
    cam = _ours(_write(tmp_path, "omni.yaml", KALIBR_OMNI))
    ref = _cv_omnidir(pts, _k(740.2, 738.9, 321.4, 238.2), 1.7, [-0.2, 0.05, 1e-4, -1e-4])
    assert np.abs(_project(cam, pts) - ref).max() < PX
    cam = _ours(_write(tmp_path, "pinhole.yaml", KALIBR_PINHOLE_RADTAN))
    ref = _cv_pinhole(_points(60), _k(458.654, 457.296, 367.215, 248.375),
                      [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
    assert np.abs(_project(cam, _points(60)) - ref).max() < PX
    cam = _ours(_write(tmp_path, "equi.yaml", KALIBR_EQUI))
    ref = _cv_fisheye(pts, _k(190.4, 190.1, 319.4, 241.2), [0.0083, 0.0012, -0.0004, 3e-5])
    assert np.abs(_project(cam, pts) - ref).max() < PX
    cam = _ours(_write(tmp_path, "ds.yaml", KALIBR_DS))
    ref = _ds_closed_form(pts, 349.7560023050409, 348.72454229977037, 365.89440762590149,
                          249.32995565708704, -0.2409573942178872, 0.566996899163044)
    assert np.abs(_project(cam, pts) - ref).max() < PX
    cam = _ours(_write(tmp_path, "eucm.yaml", KALIBR_EUCM))
    ref = _eucm_closed_form(pts, 460.76484651566468, 459.4051018049483, 365.8937161309615,
                            249.33499869752445, 0.5903365915227143, 1.127468196965374)
    assert np.abs(_project(cam, pts) - ref).max() < PX


def _opencv_text(fields: dict, xml: bool = False) -> str:
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | (
        cv2.FILE_STORAGE_FORMAT_XML if xml else cv2.FILE_STORAGE_FORMAT_YAML)
    fs = cv2.FileStorage("", flags)
    for key, value in fields.items():
        fs.write(key, value)
    return fs.releaseAndGetString()


def test_opencv_layouts_project_as_opencv(tmp_path):
    K = np.array(_k(740.2, 738.9, 321.4, 238.2, s=0.8))
    D = np.array([[-0.2, 0.05, 1e-4, -1e-4]])
    pts = _points(80)
    # cv2.omnidir: K, D, xi (image size given); the omnidir sample's keys, XML, no size
    for name, text in (
            ("omni.yaml", _opencv_text({"image_width": 640, "image_height": 480, "K": K,
                                        "D": D, "xi": 1.7})),
            ("sample.xml", _opencv_text({"camera_matrix": K, "distortion_coefficients": D,
                                         "xi": 1.7}, xml=True))):
        cam = _ours(_write(tmp_path, name, text), size=(640, 480))
        assert np.abs(_project(cam, pts) - _cv_omnidir(pts, K, 1.7, D)).max() < PX
    # cv2.fisheye: K, D of 4, no xi
    k_fisheye = np.array(_k(190.4, 190.1, 319.4, 241.2))
    d_fisheye = np.array([0.0083, 0.0012, -0.0004, 3e-5])
    cam = _ours(_write(tmp_path, "fisheye.yaml", _opencv_text({
        "image_width": 640, "image_height": 480, "K": k_fisheye,
        "D": d_fisheye.reshape(4, 1)})))
    assert isinstance(cam, KannalaBrandtCamera)
    assert np.abs(_project(cam, pts) - _cv_fisheye(pts, k_fisheye, d_fisheye)).max() < PX
    # cv2.calibrateCamera: camera_matrix, 5 or 8 coefficients
    k_pinhole = np.array(_k(458.654, 457.296, 367.215, 248.375))
    front = _points(60)
    for d in ([-0.2834, 0.0739, 1.9e-4, 1.8e-5, 0.0012],
              [0.479, 0.0267, 4.4e-5, -1.2e-5, 9.0e-5, 0.767, 0.0963, 0.0014]):
        cam = _ours(_write(tmp_path, f"pinhole{len(d)}.yaml", _opencv_text({
            "image_width": 752, "image_height": 480, "camera_matrix": k_pinhole,
            "distortion_coefficients": np.array([d])})))
        assert isinstance(cam, PinholeRadtan8Camera)
        assert np.abs(_project(cam, front) - _cv_pinhole(front, k_pinhole, d)).max() < PX


def _basalt(cameras: list[tuple[str, dict, list[int]]], poses=None) -> str:
    poses = poses or [{"px": 0.0, "py": 0.0, "pz": 0.0, "qx": 0.0, "qy": 0.0, "qz": 0.0,
                       "qw": 1.0}] * len(cameras)
    return json.dumps({"value0": {
        "T_imu_cam": poses,
        "intrinsics": [{"camera_type": t, "intrinsics": p} for t, p, _ in cameras],
        "resolution": [r for _, _, r in cameras],
        "vignette": [], "calib_accel_bias": [0.0] * 9, "calib_gyro_bias": [0.0] * 12,
        "imu_update_rate": 200.0, "accel_noise_std": [0.016, 0.016, 0.016],
        "gyro_noise_std": [0.000282] * 3, "accel_bias_std": [0.001] * 3,
        "gyro_bias_std": [0.0001] * 3, "cam_time_offset_ns": 0}}, indent=4)


BASALT_UCM = {"fx": 258.3, "fy": 257.6, "cx": 318.2, "cy": 241.1, "alpha": 0.62}
BASALT_KB4 = {"fx": 190.4, "fy": 190.1, "cx": 319.4, "cy": 241.2, "k1": 0.0083, "k2": 0.0012,
              "k3": -0.0004, "k4": 3e-5}
BASALT_DS = {"fx": 349.7560023050409, "fy": 348.72454229977037, "cx": 365.89440762590149,
             "cy": 249.32995565708704, "xi": -0.2409573942178872, "alpha": 0.566996899163044}
BASALT_EUCM = {"fx": 460.76484651566468, "fy": 459.4051018049483, "cx": 365.8937161309615,
               "cy": 249.33499869752445, "alpha": 0.5903365915227143, "beta": 1.127468196965374}


def test_basalt_cameras_project_as_basalts_formulas_and_opencv(tmp_path):
    path = _write(tmp_path, "calibration.json", _basalt([
        ("ucm", BASALT_UCM, [640, 480]), ("kb4", BASALT_KB4, [640, 480]),
        ("ds", BASALT_DS, [752, 480]), ("eucm", BASALT_EUCM, [752, 480]),
        ("pinhole", {"fx": 458.654, "fy": 457.296, "cx": 367.215, "cy": 248.375},
         [752, 480])]))
    cf = read_camera_file(path)
    assert list(cf.cameras) == ["cam0", "cam1", "cam2", "cam3", "cam4"]
    pts = _points(80)
    u = BASALT_UCM
    ucm = cf.camera("cam0").camera
    assert np.abs(_project(ucm, pts) - _ucm_closed_form(pts, *u.values())).max() < PX
    a = u["alpha"]  # ucm is cv2.omnidir with xi = alpha / (1 - alpha), f = f_ucm / (1 - alpha)
    ref = _cv_omnidir(pts, _k(u["fx"] / (1 - a), u["fy"] / (1 - a), u["cx"], u["cy"]),
                      a / (1 - a), [0, 0, 0, 0])
    assert np.abs(_project(ucm, pts) - ref).max() < PX  # two forms of one formula
    kb = BASALT_KB4
    ref = _cv_fisheye(pts, _k(kb["fx"], kb["fy"], kb["cx"], kb["cy"]),
                      [kb["k1"], kb["k2"], kb["k3"], kb["k4"]])
    assert np.abs(_project(cf.camera("cam1").camera, pts) - ref).max() < PX
    ref = _ds_closed_form(pts, *BASALT_DS.values())
    assert np.abs(_project(cf.camera("cam2").camera, pts) - ref).max() < PX
    ref = _eucm_closed_form(pts, *BASALT_EUCM.values())
    assert np.abs(_project(cf.camera("cam3").camera, pts) - ref).max() < PX
    front = _points(60)
    ref = _cv_pinhole(front, _k(458.654, 457.296, 367.215, 248.375), [0, 0, 0, 0])
    assert np.abs(_project(cf.camera("cam4").camera, front) - ref).max() < PX


# ---------------------------------------------------------------------------------------------
# 3. Several cameras: chosen by name; poses carried between Kalibr and basalt
# ---------------------------------------------------------------------------------------------


def _pose(rvec, t) -> np.ndarray:
    return rigid(rodrigues(np.array(rvec, float)), np.array(t, float))


T_IMU_CAM = [_pose([0.01, -0.02, 1.57], [0.065, -0.021, -0.008]),
             _pose([0.0, -0.03, 1.56], [-0.045, -0.021, -0.009])]


def _kalibr_chain(tmp_path: Path) -> Path:
    data = {}
    for i, (key, pose) in enumerate(zip(("ds", "omnidir"), T_IMU_CAM, strict=True)):
        entry = camera_files.kalibr.camera_entry(CAMERAS[key])
        if i:
            entry["T_cn_cnm1"] = (invert(pose) @ T_IMU_CAM[0]).tolist()
        entry["T_cam_imu"] = invert(pose).tolist()
        entry["rostopic"] = f"/cam{i}/image_raw"
        data[f"cam{i}"] = entry
    return _write(tmp_path, "camchain.yaml", yaml.safe_dump(data))


def test_kalibr_and_basalt_chains_choose_a_camera_by_name(tmp_path):
    chain = _kalibr_chain(tmp_path)
    cf = read_camera_file(chain)
    assert list(cf.cameras) == ["cam0", "cam1"] and cf.reference == "imu"
    with pytest.raises(ValidationError, match=r"camchain\.yaml: holds 2 cameras \(cam0, cam1\); "
                                              r"choose one with --camera NAME"):
        cf.camera()
    _exactly(cf.camera("cam1").camera, CAMERAS["omnidir"])
    _exactly(read_camera_file(chain, camera="cam0").camera().camera, CAMERAS["ds"])
    with pytest.raises(ValidationError, match=r"--camera cam2: no such camera \(the file has "
                                              r"cam0, cam1\)"):
        read_camera_file(chain, camera="cam2")
    basalt = _write(tmp_path, "calibration.json", _basalt([("ds", BASALT_DS, [752, 480]),
                                                           ("kb4", BASALT_KB4, [640, 480])]))
    assert isinstance(read_camera_file(basalt, camera="cam1").camera().camera,
                      KannalaBrandtCamera)
    with pytest.raises(ValidationError, match=r"holds 2 cameras \(cam0, cam1\)"):
        read_result(basalt, 640, 480)


def test_poses_travel_from_kalibr_to_basalt_and_back(tmp_path):
    cf = read_camera_file(_kalibr_chain(tmp_path))
    for named, pose in zip(cf.cameras.values(), T_IMU_CAM, strict=True):
        assert np.abs(named.pose - pose).max() < 1e-12
    cf = read_camera_file(_kalibr_chain(tmp_path), camera="cam1")  # one camera keeps its pose
    assert np.abs(cf.camera().pose - T_IMU_CAM[1]).max() < 1e-12
    cf = read_camera_file(_kalibr_chain(tmp_path))
    cams = [cf.cameras["cam0"], dataclasses.replace(
        cf.cameras["cam1"], camera=convert(cf.cameras["cam1"].camera, "kb4").camera)]
    basalt = write_camera_file(tmp_path / "calibration.json", "basalt", cams, cf.reference)
    back = read_camera_file(basalt)
    assert back.reference == "imu"
    for named, pose in zip(back.cameras.values(), T_IMU_CAM, strict=True):
        assert np.abs(named.pose - pose).max() < 1e-12
    data = json.loads(basalt.read_text())["value0"]
    assert data["accel_noise_std"] == [0.016] * 3 and len(data["vignette"]) == 2
    chain = write_camera_file(tmp_path / "again.yaml", "kalibr", back)
    entries = yaml.safe_load(chain.read_text())
    assert "T_cn_cnm1" not in entries["cam0"]
    expected = invert(T_IMU_CAM[1]) @ T_IMU_CAM[0]
    assert np.abs(np.array(entries["cam1"]["T_cn_cnm1"]) - expected).max() < 1e-12
    assert np.abs(np.array(entries["cam1"]["T_cam_imu"]) - invert(T_IMU_CAM[1])).max() < 1e-12


# ---------------------------------------------------------------------------------------------
# 4. camodocal and mrcal
# ---------------------------------------------------------------------------------------------

VINS_PINHOLE = """\
%YAML:1.0

#common parameters
imu_topic: "/imu0"
image_topic: "/cam0/image_raw"
output_path: "/home/tony-ws1/output/"

#camera calibration
model_type: PINHOLE
camera_name: camera
image_width: 752
image_height: 480
distortion_parameters:
   k1: -2.917e-01
   k2: 8.228e-02
   p1: 5.333e-05
   p2: -1.578e-04
projection_parameters:
   fx: 4.616e+02
   fy: 4.603e+02
   cx: 3.630e+02
   cy: 2.481e+02

extrinsicRotation: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [0.0148655429818, -0.999880929698, 0.00414029679422,
           0.999557249008, 0.0149672133247, 0.025715529948,
           -0.0257744366974, 0.00375618835797, 0.999660727178]
"""
CAMODOCAL_KB = """\
%YAML:1.0
---
model_type: KANNALA_BRANDT
camera_name: camera
image_width: 640
image_height: 480
projection_parameters:
   k2: 8.3000000000000001e-03
   k3: 1.1999999999999999e-03
   k4: -4.0000000000000002e-04
   k5: 3.0000000000000001e-05
   mu: 1.9040000000000001e+02
   mv: 1.9010000000000000e+02
   u0: 3.1940000000000000e+02
   v0: 2.4120000000000000e+02
"""
CAMODOCAL_MEI = """\
%YAML:1.0
---
model_type: MEI
camera_name: cam1
image_width: 640
image_height: 480
mirror_parameters:
   xi: 1.7
distortion_parameters:
   k1: -0.2
   k2: 0.05
   p1: 1.0e-04
   p2: -1.0e-04
projection_parameters:
   gamma1: 740.2
   gamma2: 738.9
   u0: 321.4
   v0: 238.2
"""


def test_camodocal_mappings_project_as_opencv(tmp_path):
    pts = _points(80)
    # KANNALA_BRANDT: k2..k5 are kb4's k1..k4, mu / mv its fx / fy (EquidistantCamera.cc)
    cam = _ours(_write(tmp_path, "kb.yaml", CAMODOCAL_KB))
    ref = _cv_fisheye(pts, _k(190.4, 190.1, 319.4, 241.2), [0.0083, 0.0012, -0.0004, 3e-5])
    assert np.abs(_project(cam, pts) - ref).max() < PX
    # MEI: gamma1 / gamma2 are cv2.omnidir's fu / fv (CataCamera.cc)
    cf = read_camera_file(_write(tmp_path, "mei.yaml", CAMODOCAL_MEI))
    assert cf.format == "camodocal" and list(cf.cameras) == ["cam1"]
    ref = _cv_omnidir(pts, _k(740.2, 738.9, 321.4, 238.2), 1.7, [-0.2, 0.05, 1e-4, -1e-4])
    assert np.abs(_project(cf.camera().camera, pts) - ref).max() < PX
    # VINS-Mono's config: the camera among other keys (an opencv-matrix too)
    cam = _ours(_write(tmp_path, "euroc_config.yaml", VINS_PINHOLE))
    front = _points(60)
    ref = _cv_pinhole(front, _k(461.6, 460.3, 363.0, 248.1),
                      [-0.2917, 0.08228, 5.333e-05, -1.578e-04])
    assert np.abs(_project(cam, front) - ref).max() < PX
    # model_type is compared case-insensitively by CameraFactory; written upper case
    lower = _write(tmp_path, "lower.yaml", CAMODOCAL_MEI.replace("MEI", "mei"))
    _exactly(_ours(lower), CAMERAS["omnidir"])
    text = write_camera_file(tmp_path / "out.yaml", "camodocal", cf).read_text()
    assert text.startswith("%YAML:1.0\n") and "model_type: MEI\n" in text
    assert "camera_name: cam1\n" in text and "   gamma1: 740.2\n" in text


MRCAL_OPENCV8 = """\
# generated on 2020-11-14 21:49:59 with   /home/dima/jpl/deltapose-lite/calibrate-extrinsics
{
    'lensmodel':  'LENSMODEL_OPENCV8',

    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....
    'intrinsics': [ 2073.872915, 2077.452267, 3004.686823, 1997.377253, 0.4791613797, \
0.0266824914, 4.398264387e-05, -1.180073913e-05, 8.959722542e-05, 0.7666912469, \
0.09633561231, 0.001407513313,],

    'valid_intrinsics_region': [
    [ 622, 0 ],
    [ 0, 634 ],
    [ 622, 0 ],
],

    # extrinsics are rt_fromref
    'extrinsics': [ 0.01, -0.02, 0.03, 0.5, 0, 0,],

    'imagersize': [ 6016, 4016,],

    'icam_intrinsics': 0,
    'optimization_inputs': b'P)h>@6aWAK2mk;8AprP8D`%|$007_s000gE6aZ;%baH8Kb7^C9E^csn0RRvH',
}
"""


def test_mrcal_opencv_models_project_as_opencv(tmp_path):
    path = _write(tmp_path, "opencv8-0.cameramodel", MRCAL_OPENCV8)
    cf = read_camera_file(path)
    cam = cf.camera().camera
    assert isinstance(cam, PinholeRadtan8Camera) and cam.size == (6016, 4016)
    values = [2073.872915, 2077.452267, 3004.686823, 1997.377253, 0.4791613797, 0.0266824914,
              4.398264387e-05, -1.180073913e-05, 8.959722542e-05, 0.7666912469, 0.09633561231,
              0.001407513313]
    assert cam.params().tolist() == values
    front = _points(60)
    ref = _cv_pinhole(front, _k(*values[:4]), values[4:])
    assert np.abs(_project(cam, front) - ref).max() < PX  # pixels up to ~1e4: 2e-12 px
    # 'extrinsics' is rt_cam_ref: the pose is its inverse
    assert np.abs(invert(cf.camera().pose)
                  - _pose([0.01, -0.02, 0.03], [0.5, 0, 0])).max() < 1e-12
    four = MRCAL_OPENCV8.replace("OPENCV8", "OPENCV4").replace(
        ", 8.959722542e-05, 0.7666912469, \\\n0.09633561231, 0.001407513313,]", ",]")
    four = four.replace("8.959722542e-05, 0.7666912469, 0.09633561231, 0.001407513313,]", "]")
    cam4 = _ours(_write(tmp_path, "four.cameramodel", four))
    assert isinstance(cam4, UnifiedCamera) and cam4.xi == 0.0
    assert np.abs(_project(cam4, front) - _cv_pinhole(front, _k(*values[:4]), values[4:8])
                  ).max() < PX
    legacy = _write(tmp_path, "legacy.cameramodel", four.replace(
        "'lensmodel':  'LENSMODEL_OPENCV4'", "'distortion_model': 'DISTORTION_OPENCV4'"))
    _exactly(_ours(legacy), cam4)
    written = write_camera_file(tmp_path / "out.cameramodel", "mrcal", cf).read_text()
    assert "'lensmodel':  'LENSMODEL_OPENCV8'" in written and "'extrinsics': [" in written
    back = read_camera_file(tmp_path / "out.cameramodel")
    assert np.abs(back.camera().pose - cf.camera().pose).max() < 1e-12


def test_mrcal_files_are_never_evaluated_and_other_lens_models_are_named(tmp_path):
    marker = tmp_path / "evaluated"
    evil = _write(tmp_path, "evil.cameramodel",
                  f"__import__('pathlib').Path({str(marker)!r}).touch()\n")
    with pytest.raises(ValidationError, match="not a mrcal .cameramodel"):
        read_camera_file(evil)
    assert not marker.exists()
    # (a splined model is read, projected by mrcal: tests/validate/models/test_camera_files_
    # stereo_mrcal.py)
    cahvor = _write(tmp_path, "cahvor.cameramodel", MRCAL_OPENCV8.replace(
        "LENSMODEL_OPENCV8", "LENSMODEL_CAHVOR"))
    with pytest.raises(ValidationError, match=r"lensmodel: 'LENSMODEL_CAHVOR' is not supported"):
        read_camera_file(cahvor)


# ---------------------------------------------------------------------------------------------
# 5. Conversions
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("source", "target"), [
    (dataclasses.replace(MEI, k1=0.0, k2=0.0, p1=0.0, p2=0.0), "ucm"),
    (CAMERAS["ucm"], "omnidir"), (CAMERAS["ucm"], "ds"), (CAMERAS["ucm"], "eucm"),
    (dataclasses.replace(CAMERAS["ds"], xi=0.0), "ucm"),
    (dataclasses.replace(CAMERAS["eucm"], beta=1.0), "ucm"),
    (dataclasses.replace(CAMERAS["eucm"], beta=1.0), "omnidir"),
    (dataclasses.replace(CAMERAS["radtan5"], k3=0.0), "omnidir"),
    (CAMERAS["pinhole-radtan"], "pinhole_radtan8"),
], ids=lambda v: v if isinstance(v, str) else v.MODEL)
def test_closed_form_conversions_are_exact(source, target):
    conv = convert(source, target)
    assert conv.method == "closed form" and conv.exact and not conv.starts
    assert conv.max_px < 1e-9 and conv.uncovered == 0  # rounding only


@pytest.mark.parametrize("target", ["ds", "kb4"])
def test_a_fitted_conversion_does_not_depend_on_its_start(target):
    """The brief's distorted Mei camera (xi 1.7, k1 -0.2, k2 0.05, p1 1e-4, p2 -1e-4): every
    start ends within 0.01 px mean of the best (measured: kb4, 4 starts, mean 0.0161 px, all
    within 1e-9 px; ds, 5 starts, 4 at mean 0.0179 px and one in the other basin of its xi
    profile at 0.0268 px), and the result kept is the best."""
    conv = convert(MEI, target)
    assert conv.method == "fit" and len(conv.starts) >= 4
    means = [s.mean_px for s in conv.starts]
    assert max(means) - min(means) < 0.01, conv.starts
    assert conv.mean_px < min(means) + 1e-6  # the least cost: the least mean to rounding
    if target == "ds":
        assert conv.starts[0].label == "closed-form neighbour"
    assert conv.mean_px < 0.02 and conv.max_px < 0.2 and conv.uncovered == 0


def test_a_camera_beyond_90_degrees_does_not_convert_to_a_pinhole():
    with pytest.raises(ValueError, match=r"beyond 90 degrees, which pinhole_radtan8 cannot"):
        convert(dataclasses.replace(MEI, fu=500.0, fv=500.0), "pinhole_radtan8")


# ---------------------------------------------------------------------------------------------
# 6. read_result / read_calibration: every format, converted to the unified model
# ---------------------------------------------------------------------------------------------


def test_read_result_converts_another_model_and_logs_the_difference(tmp_path, caplog):
    path = write_camera_file(tmp_path / "calibration.json", "basalt", CAMERAS["eucm"])
    with caplog.at_level(logging.WARNING, logger="omnisynth.validate.models.results"):
        camera = read_result(path, 752, 480)
    assert isinstance(camera, UnifiedCamera) and camera.size == (752, 480)
    assert "eucm camera converted to the unified model (fitted): mean" in caplog.text
    exact = write_camera_file(tmp_path / "ucm.json", "json", CAMERAS["ucm"])
    camera, stated = read_calibration(exact, "--camera", (1, 1))
    assert stated == (640, 480) and camera.xi == pytest.approx(0.62 / 0.38, rel=1e-15)


def test_read_result_refuses_a_conversion_over_half_a_pixel(tmp_path):
    kb4 = KannalaBrandtCamera(640, 480, 250.6, 250.1, 319.4, 241.2, -0.013, -0.006, 0.004,
                              -0.0012)  # folds at 108 degrees: Mei misses it by 1.6 px
    path = write_camera_file(tmp_path / "cam.yaml", "kalibr", kb4)
    with pytest.raises(ValidationError, match=r"^--calibration .*cam\.yaml: its kb4 camera "
                                              r"converts to the unified model with up to "
                                              r"1\.\d+ px .* more than 0\.5 px"):
        read_result(path, 640, 480, flag="--calibration")


def test_read_result_takes_a_sizeless_file_at_the_datasets_size(tmp_path):
    path = _write(tmp_path, "sample.xml", _opencv_text({
        "camera_matrix": MEI.K, "distortion_coefficients": MEI.D.reshape(1, 4), "xi": MEI.xi},
        xml=True))
    assert read_result(path, 640, 480) == MEI
    with pytest.raises(ValidationError, match=r"sample\.xml: has no image size; pass --size"):
        read_camera_file(path)


# ---------------------------------------------------------------------------------------------
# 7. omnisynth camera show / convert
# ---------------------------------------------------------------------------------------------


def _one_line_error(capsys, code: int, *named: str) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("omnisynth: error: "), err
    for text in named:
        assert text in err, (text, err)
    return err


def test_camera_show_prints_the_model_parameters_size_fov_and_conversions(tmp_path, capsys):
    chain = _kalibr_chain(tmp_path)
    assert main(["camera", "show", str(chain), "--camera", "cam0"]) == 0
    out = capsys.readouterr().out
    assert "camera: cam0 (the file also holds cam1)" in out
    assert "model: ds (DoubleSphereCamera)" in out
    assert "image size: 752x480 (stated in the file)" in out
    assert "  xi     -0.2409573942178872\n" in out and "  alpha  0.566996899163044\n" in out
    assert "field of view: " in out and "pose in the imu frame" in out
    for other in ("omnidir", "ucm", "kb4", "eucm", "pinhole_radtan8"):
        assert f"\n  {other}" in out
    assert "mean " in out and " px, max " in out
    _one_line_error(capsys, main(["camera", "show", str(chain)]),
                    f"FILE {chain}: holds 2 cameras (cam0, cam1); choose one with --camera NAME")


def test_camera_show_of_a_sizeless_file_needs_size(tmp_path, capsys):
    path = _write(tmp_path, "omni.xml", _opencv_text({"K": MEI.K, "D": MEI.D.reshape(1, 4),
                                                      "xi": MEI.xi}, xml=True))
    _one_line_error(capsys, main(["camera", "show", str(path)]),
                    f"FILE {path}: has no image size; pass --size WxH")
    assert main(["camera", "show", str(path), "--size", "640x480"]) == 0
    assert "image size: 640x480 (from --size)" in capsys.readouterr().out
    stated = write_camera_file(tmp_path / "stated.yaml", "opencv", MEI)
    _one_line_error(capsys, main(["camera", "show", str(stated), "--size", "800x600"]),
                    "--size 800x600: ", "states 640x480")


def test_camera_convert_converts_only_what_the_format_cannot_hold(tmp_path, capsys):
    chain = _kalibr_chain(tmp_path)
    out = tmp_path / "calibration.json"
    assert main(["camera", "convert", str(chain), "--to", "basalt", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cam0: ds, kept (basalt calibration.json holds it)" in printed
    assert "cam1: omnidir -> " in printed and "fitted over the image" in printed
    assert f"wrote {out} (basalt calibration.json)" in printed
    cf = read_camera_file(out)
    _exactly(cf.cameras["cam0"].camera, CAMERAS["ds"])
    assert cf.cameras["cam1"].camera.MODEL in ("ucm", "eucm", "ds", "kb4")
    # --model asks for a model; the format's fixed parameters hold (Kalibr: no skew)
    skewed = write_camera_file(tmp_path / "skew.yaml", "opencv", CAMERAS["omnidir-skew"])
    chain2 = tmp_path / "chain.yaml"
    assert main(["camera", "convert", str(skewed), "--to", "kalibr", "--out", str(chain2)]) == 0
    assert "camera: omnidir -> omnidir: fitted over the image" in capsys.readouterr().out
    assert read_camera_file(chain2).camera().camera.s == 0.0
    ucm = tmp_path / "ucm.yaml"
    assert main(["camera", "convert", str(chain), "--camera", "cam0", "--to", "kalibr",
                 "--model", "eucm", "--out", str(ucm)]) == 0
    assert "cam0: ds -> eucm: fitted" in capsys.readouterr().out
    assert isinstance(read_camera_file(ucm).camera().camera, EucmCamera)


def test_camera_convert_refuses_in_one_line(tmp_path, capsys):
    chain = _kalibr_chain(tmp_path)
    out = tmp_path / "out.yaml"
    _one_line_error(capsys, main(["camera", "convert", str(chain), "--to", "opencv", "--out",
                                  str(out)]), "OpenCV FileStorage holds one camera or a stereo "
                    "pair of one image size; cam0 is 752x480 and cam1 640x480", "--camera NAME")
    _one_line_error(capsys, main(["camera", "convert", str(chain), "--camera", "cam1", "--to",
                                  "mrcal", "--out", str(out)]),
                    "--to mrcal: cam1's omnidir camera converts to pinhole_radtan8 leaving ",
                    "% of the image's rays unprojected")
    _one_line_error(capsys, main(["camera", "convert", str(chain), "--camera", "cam1", "--to",
                                  "basalt", "--model", "omnidir", "--out", str(out)]),
                    "--model omnidir: basalt calibration.json cannot hold omnidir")
    with pytest.raises(SystemExit) as exit_:  # argparse's one line (OneLineParser)
        main(["camera", "convert", str(chain), "--to", "nope", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and len(err.splitlines()) == 1
    assert err.startswith("omnisynth camera convert: error: argument --to: invalid choice: "
                          "'nope'"), err
    _one_line_error(capsys, main(["camera", "convert", str(chain), "--to", "json", "--out",
                                  str(chain)]), f"--out {chain}: is FILE itself")
    _one_line_error(capsys, main(["camera", "convert", str(chain), "--to", "json", "--out",
                                  str(tmp_path)]), f"--out {tmp_path}: is a folder")
    assert not out.exists()


BAD_FILES = [
    ("basalt-type.json", _basalt([("fov", {"fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0,
                                           "w": 1.0}, [640, 480])]),
     "value0.intrinsics[0].camera_type: expected one of 'ucm', 'eucm', 'ds', 'kb4', 'pinhole'"),
    ("basalt-key.json", _basalt([("ds", {k: v for k, v in BASALT_DS.items() if k != "alpha"},
                                  [752, 480])]),
     "value0.intrinsics[0].intrinsics: missing alpha"),
    ("basalt-string.json", _basalt([("ucm", {**BASALT_UCM, "alpha": "0.6"}, [640, 480])]),
     "value0.intrinsics[0].intrinsics.alpha: expected a number, got '0.6'"),
    ("basalt-quaternion.json", _basalt([("ucm", BASALT_UCM, [640, 480])], poses=[
        {"px": 0.0, "py": 0.0, "pz": 0.0, "qx": 0.5, "qy": 0.0, "qz": 0.0, "qw": 0.5}]),
     "value0.T_imu_cam[0]: the quaternion must have unit length"),
    ("basalt-range.json", _basalt([("eucm", {**BASALT_EUCM, "beta": -1.0}, [752, 480])]),
     "camera.beta: must be > 0"),
    ("kalibr-eucm.yaml", KALIBR_EUCM.replace("[0.5903365915227143, 1.127468196965374, ",
                                             "[1.127468196965374, "),
     "cam0.intrinsics: expected a list of 6 numbers [alpha, beta, fu, fv, pu, pv]"),
    ("kalibr-fov.yaml", KALIBR_PINHOLE_RADTAN.replace("radtan", "fov"),
     "cam0.distortion_model: camera_model 'pinhole' takes equidistant, radtan, got 'fov'"),
    ("kalibr-pose.yaml", KALIBR_DS + "  T_cam_imu: [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], "
                                     "[0, 0, 0, 1]]\n", "cam0.T_cam_imu: not a rotation"),
    ("opencv-12.yaml", _opencv_text({"K": MEI.K, "D": np.zeros((1, 12))}),
     "D: expected 4 or 5 or 8 values, got 12"),
    ("opencv-skew.yaml", _opencv_text({"K": CAMERAS["omnidir-skew"].K, "D": np.zeros((1, 4))}),
     "K[0][1]: cv2.fisheye's model (kb4) has no skew"),
    ("opencv-cols.xml", '<?xml version="1.0"?>\n<opencv_storage>\n<K type_id="opencv-matrix">'
                        "<rows>3</rows><dt>d</dt><data>1 0 0 0 1 0 0 0 1</data></K>\n"
                        "</opencv_storage>\n", "K: an opencv-matrix needs integer rows and cols"),
    ("camodocal-model.yaml", CAMODOCAL_MEI.replace("MEI", "SCARAMUZZA"),
     "model_type: expected one of MEI, KANNALA_BRANDT, PINHOLE, got 'SCARAMUZZA'"),
    ("camodocal-missing.yaml", CAMODOCAL_KB.split("projection_parameters")[0] + "x: 1\n",
     "projection_parameters: expected a mapping, got None"),
    ("camodocal-string.yaml", CAMODOCAL_MEI.replace("gamma1: 740.2", "gamma1: '740.2'"),
     "projection_parameters.gamma1: expected a number, got '740.2'"),
    ("mrcal-keys.cameramodel", "{'lensmodel': 'LENSMODEL_PINHOLE', 'intrinsics': [1.0, 1.0, "
                               "1.0, 1.0], 'imagersize': [640, 480]}\n",
     "missing 'extrinsics' (mrcal needs 'lensmodel', 'intrinsics', 'extrinsics', 'imagersize')"),
    ("mrcal-count.cameramodel", MRCAL_OPENCV8.replace(" 0.001407513313,]", "]"),
     "intrinsics: expected a list of 12 numbers (fx, fy, cx, cy and 8 distortion values for "
     "LENSMODEL_OPENCV8)"),
    ("mrcal-cahvor.cameramodel", MRCAL_OPENCV8.replace("LENSMODEL_OPENCV8", "LENSMODEL_CAHVOR"),
     "lensmodel: 'LENSMODEL_CAHVOR' is not supported"),
    ("json-model.json", json.dumps({"model": "fisheye", "width": 640, "height": 480}),
     "model: expected one of omnidir, ucm, ds, kb4, eucm, pinhole_radtan8 or mrcal, got "
     "'fisheye'"),
    ("json-missing.json", json.dumps({"model": "ds", "width": 752, "height": 480,
                                      **{k: v for k, v in BASALT_DS.items() if k != "alpha"}}),
     "camera: missing required key(s) alpha"),
    ("json-cameras.json", json.dumps({"cameras": {"a": {"model": "ucm", **BASALT_UCM},
                                                  "b": {"model": "kb4", **BASALT_KB4}}}),
     "camera a has no image size; pass --size WxH"),
]


@pytest.mark.parametrize(("name", "content", "message"), BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_a_bad_camera_file_is_one_line_naming_the_file_and_the_field(name, content, message,
                                                                     tmp_path, capsys):
    path = _write(tmp_path, name, content)
    err = _one_line_error(capsys, main(["camera", "show", str(path)]), message)
    assert err.startswith(f"omnisynth: error: FILE {path}: "), err
    with pytest.raises(ValidationError, match=r"^--result "):  # the same for every command
        read_result(path, 640, 480)  # (the sizeless pair: several cameras)


def test_every_format_module_cites_what_it_was_checked_against():
    for module in (camera_files.kalibr, camera_files.opencv, camera_files.basalt,
                   camera_files.camodocal, camera_files.mrcal, camera_files.omnisynth_json):
        assert "Checked against:" in module.__doc__ and "Mapping" in module.__doc__


# ---------------------------------------------------------------------------------------------
# Untrusted files: regular files only, a size cap, no NUL (issue 26, item 3)
# ---------------------------------------------------------------------------------------------


def test_a_fifo_or_a_device_is_refused_without_reading(tmp_path):
    """A FIFO without a writer would block a plain open; /dev/zero would be read until memory
    runs out (st_size is 0): both refused before reading, naming the file."""
    import os

    fifo = tmp_path / "camchain.yaml"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero")):
        with pytest.raises(ValidationError, match="not a regular file") as err:
            read_camera_file(path, flag="--result")
        assert str(err.value).startswith(f"--result {path}:")


def test_a_camera_file_past_the_cap_is_refused(tmp_path):
    from omnisynth.validate.models.camera_files import MAX_FILE_BYTES

    path = tmp_path / "big.yaml"
    with open(path, "wb") as fh:  # sparse: the cap is checked before any byte is read
        fh.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ValidationError, match=f"more than {MAX_FILE_BYTES >> 20} MiB"):
        read_camera_file(path)


def test_a_nul_byte_in_a_camera_file_is_refused(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_bytes(b"cam0:\n  camera_model: omni\x00\n")
    with pytest.raises(ValidationError, match="not a text file"):
        read_camera_file(path)
