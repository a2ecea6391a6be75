"""Issue 21, item 4: OpenCV stereo calibration files and mrcal's splined model in the camera
files (validate/models/camera_files) and the projection difference (validate/metrics/compare).

* an OpenCV stereo file (cv2.fisheye.stereoCalibrate's K1, D1, K2, D2, R, T as its users save
  them with cv2.FileStorage; stereo_calib.cpp's M1, D1, M2, D2; the omnidir stereo sample's
  camera_matrix_1, ..., extrinsic_parameters) reads as two cameras, ``left`` / ``right`` (or
  ``1`` / ``2``), each camera's model decided by its D and xi, the pair's R, T kept as the
  right camera's pose in the left one's frame; written back, the same parameters exactly;
* a camera of mrcal's splined model is compared (the projection difference over a pixel
  grid, its maps through mrcal) and written in omnisynth JSON and read back, as it is read
  from a .cameramodel; a configuration mrcal would abort on is refused by name.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from omnisynth.commands import main
from omnisynth.core.geometry import invert, rigid, rodrigues
from omnisynth.render.cameras import KannalaBrandtCamera, PinholeRadtan8Camera, UnifiedCamera
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.metrics.compare import projection_difference
from omnisynth.validate.models.camera_files import read_camera_file, write_camera_file
from omnisynth.validate.models.camera_files.mrcal import MrcalFileCamera, mrcal_camera
from omnisynth.validate.models.mrcal_bridge import MrcalCamera, unavailable_reason

# ---------------------------------------------------------------------------------------------
# OpenCV stereo files
# ---------------------------------------------------------------------------------------------

K1 = np.array([[286.2, 0.0, 421.6], [0.0, 285.9, 402.3], [0.0, 0.0, 1.0]])
D1 = np.array([[-0.0089, 0.0461, -0.0433, 0.0081]])  # Kannala-Brandt k1..k4
K2 = np.array([[285.7, 0.0, 417.9], [0.0, 285.4, 399.8], [0.0, 0.0, 1.0]])
D2 = np.array([[-0.0067, 0.0412, -0.0389, 0.0069]])
R = rodrigues(np.array([0.0021, -0.0135, 0.0008]))
T = np.array([[-0.0641], [0.0002], [0.0004]])  # metres: a 6.4 cm baseline
PAIR = rigid(R, T.ravel())  # X_right = R X_left + T


def _storage(path: Path, fields: dict, xml: bool = False) -> Path:
    """``fields`` written with cv2.FileStorage, as OpenCV's users save a calibration."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | (
        cv2.FILE_STORAGE_FORMAT_XML if xml else cv2.FILE_STORAGE_FORMAT_YAML))
    for key, value in fields.items():
        fs.write(key, value)
    fs.release()
    return path


def test_a_fisheye_stereo_file_reads_as_two_cameras_with_their_relative_pose(tmp_path):
    path = _storage(tmp_path / "stereo.yaml", {"image_width": 848, "image_height": 800,
                                               "K1": K1, "D1": D1, "K2": K2, "D2": D2,
                                               "R": R, "T": T})
    cf = read_camera_file(path)
    assert cf.format == "opencv" and list(cf.cameras) == ["left", "right"]
    assert cf.reference == "left" and cf.aliases == {"1": "left", "2": "right"}
    left, right = cf.cameras["left"], cf.cameras["right"]
    assert left.camera == KannalaBrandtCamera(848, 800, 286.2, 285.9, 421.6, 402.3,
                                              *D1.ravel().tolist())
    assert right.camera == KannalaBrandtCamera(848, 800, 285.7, 285.4, 417.9, 399.8,
                                               *D2.ravel().tolist())
    assert left.stated_size == right.stated_size == (848, 800)
    assert left.held.startswith("K1, D1 (Kannala-Brandt k1..k4), no xi")
    assert right.held.startswith("K2, D2 (Kannala-Brandt k1..k4), no xi")
    np.testing.assert_array_equal(left.pose, np.eye(4))
    # the right camera's pose in the left frame: a point of the right frame, seen from the left
    np.testing.assert_allclose(invert(right.pose), PAIR, atol=1e-15)
    # --camera takes the names and the aliases, and says both when it finds neither
    assert read_camera_file(path, camera="2").camera("2").camera == right.camera
    assert read_camera_file(path, camera="right").camera("right").camera == right.camera
    assert cf.camera("1") is left
    with pytest.raises(ValidationError, match=r"stereo\.yaml: --camera 3: no such camera "
                                              r"\(the file has left \(or 1\), right \(or 2\)\)"):
        read_camera_file(path, camera="3")
    with pytest.raises(ValidationError, match=r"holds 2 cameras \(left \(or 1\), right \(or "
                                              r"2\)\); choose one with --camera NAME"):
        cf.camera()


def test_the_samples_stereo_files_read_with_their_own_names(tmp_path):
    # stereo_calib.cpp's intrinsics.yml: M1 D1 M2 D2 (CALIB_RATIONAL_MODEL: 8), no size
    m1 = np.array([[520.1, 0.0, 318.4], [0.0, 520.4, 241.7], [0.0, 0.0, 1.0]])
    d8 = np.array([[-0.21, 0.07, 1e-4, -2e-4, 0.0, 0.11, 0.02, 0.003]])
    d5 = np.array([[-0.28, 0.08, 2e-4, 1e-5, -0.01]])
    intrinsics = _storage(tmp_path / "intrinsics.yml", {"M1": m1, "D1": d8, "M2": m1, "D2": d5})
    with pytest.raises(ValidationError, match=r"has no image size; pass --size WxH"):
        read_camera_file(intrinsics, camera="left")
    cf = read_camera_file(intrinsics, size=(640, 480))
    assert cf.reference is None and all(c.pose is None for c in cf.cameras.values())
    assert cf.cameras["left"].camera == PinholeRadtan8Camera(640, 480, 520.1, 520.4, 318.4,
                                                             241.7, *d8.ravel().tolist())
    assert cf.cameras["right"].camera.params()[4:9].tolist() == d5.ravel().tolist()
    assert cf.cameras["left"].held.startswith("M1, D1 (k1, k2, p1, p2, k3, k4, k5, k6)")
    # the omnidir stereo sample: camera_matrix_1, distortion_coefficients_1, xi_1 (a number),
    # ..._2, extrinsic_parameters = [om, T] (1x6), no size; XML as the sample's default name
    k = np.array([[740.2, 0.4, 321.4], [0.0, 738.9, 238.2], [0.0, 0.0, 1.0]])
    d = np.array([[-0.2, 0.05, 1e-4, -1e-4]])
    om_t = np.hstack([cv2.Rodrigues(R)[0].ravel(), T.ravel()]).reshape(1, 6)
    omni = _storage(tmp_path / "out_camera_params_stereo.xml", {
        "camera_matrix_1": k, "distortion_coefficients_1": d, "xi_1": 1.7,
        "camera_matrix_2": k, "distortion_coefficients_2": d, "xi_2": 1.69,
        "extrinsic_parameters": om_t}, xml=True)
    cf = read_camera_file(omni, size=(640, 480))
    left, right = cf.cameras["left"].camera, cf.cameras["right"].camera
    assert left == UnifiedCamera.from_opencv(k, d, 1.7, 640, 480) and right.xi == 1.69
    assert cf.cameras["right"].held.startswith(
        "camera_matrix_2, distortion_coefficients_2 (k1, k2, p1, p2), xi_2: cv2.omnidir's")
    np.testing.assert_allclose(invert(cf.cameras["right"].pose), PAIR, atol=1e-12)
    # cv2.omnidir.stereoCalibrate's own names: K1, D1, xi1 (a 1x1 matrix), om and T
    named = _storage(tmp_path / "omnidir.yaml", {"K1": k, "D1": d, "xi1": np.array([[1.7]]),
                                                 "K2": k, "D2": d, "xi2": np.array([[1.69]]),
                                                 "om": cv2.Rodrigues(R)[0], "T": T})
    cf = read_camera_file(named, size=(640, 480))
    assert cf.cameras["left"].camera == left and cf.cameras["right"].camera == right
    np.testing.assert_allclose(invert(cf.cameras["right"].pose), PAIR, atol=1e-12)


@pytest.mark.parametrize("fmt", ["opencv", "opencv-xml"])
def test_a_stereo_pair_written_then_read_gives_the_same_cameras_and_pose(fmt, tmp_path):
    source = _storage(tmp_path / "stereo.yaml", {"image_width": 848, "image_height": 800,
                                                 "K1": K1, "D1": D1, "K2": K2, "D2": D2,
                                                 "R": R, "T": T})
    cf = read_camera_file(source)
    out = write_camera_file(tmp_path / f"out.{'xml' if fmt == 'opencv-xml' else 'yaml'}", fmt,
                            cf)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    for key, value in (("K1", K1), ("D1", D1), ("K2", K2), ("D2", D2)):
        np.testing.assert_array_equal(fs.getNode(key).mat(), value)  # exactly
    np.testing.assert_allclose(fs.getNode("R").mat(), R, atol=1e-15)
    np.testing.assert_allclose(fs.getNode("T").mat(), T, atol=1e-15)
    fs.release()
    back = read_camera_file(out)
    for name in ("left", "right"):
        assert back.cameras[name].camera == cf.cameras[name].camera  # bit for bit
        np.testing.assert_allclose(back.cameras[name].pose, cf.cameras[name].pose, atol=1e-15)
    # to a Kalibr camchain and back: cam1's T_cn_cnm1 is the pair's [R | T]
    chain = write_camera_file(tmp_path / "camchain.yaml", "kalibr", cf)
    np.testing.assert_allclose(yaml.safe_load(chain.read_text())["cam1"]["T_cn_cnm1"], PAIR,
                               atol=1e-15)
    again = write_camera_file(tmp_path / "again.yaml", "opencv", read_camera_file(chain))
    assert read_camera_file(again).cameras["right"].camera == cf.cameras["right"].camera


BAD_STEREO = [
    ("no-D2", {"K1": K1, "D1": D1, "K2": K2}, r"D2: missing \(a stereo pair needs K1, D1, K2, D2"),
    ("R-without-T", {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": R},
     r"T: missing \(R is given; a stereo pair's pose is R"),
    ("T-without-R", {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "T": T}, r"R: missing \(T is given"),
    ("R-not-a-rotation", {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": 2.0 * R, "T": T},
     r"R: not a rotation"),
    ("T-two-values", {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": R, "T": T[:2]},
     r"T: expected 3 values, got 2"),
    ("both-layouts", {"K": K1, "D": D1, "K1": K1, "D1": D1, "K2": K2, "D2": D2},
     r"K: a single camera's key beside a stereo pair's K1"),
    ("D1-seven", {"K1": K1, "D1": np.zeros((1, 7)), "K2": K2, "D2": D2},
     r"D1: expected 4 or 5 or 8 values, got 7"),
]


@pytest.mark.parametrize(("name", "fields", "message"), BAD_STEREO, ids=[b[0] for b in BAD_STEREO])
def test_a_bad_stereo_file_is_one_line_naming_the_field(name, fields, message, tmp_path):
    path = _storage(tmp_path / f"{name}.yaml", {"image_width": 848, "image_height": 800,
                                                **fields})
    with pytest.raises(ValidationError, match=message) as err:
        read_camera_file(path)
    assert len(str(err.value).splitlines()) == 1


def test_a_pair_of_two_image_sizes_or_three_cameras_is_not_an_opencv_file(tmp_path):
    a = KannalaBrandtCamera(848, 800, 286.2, 285.9, 421.6, 402.3, 0.0, 0.0, 0.0, 0.0)
    b = KannalaBrandtCamera(640, 480, 286.2, 285.9, 319.5, 239.5, 0.0, 0.0, 0.0, 0.0)
    from omnisynth.validate.models.camera_files import NamedCamera

    pair = [NamedCamera("cam0", a, a.size), NamedCamera("cam1", b, b.size)]
    with pytest.raises(ValidationError, match=r"stereo pair of one image size; cam0 is 848x800 "
                                              r"and cam1 640x480 \(write one with --camera"):
        write_camera_file(tmp_path / "out.yaml", "opencv", pair)
    with pytest.raises(ValidationError, match=r"one camera or a stereo pair, got 3"):
        write_camera_file(tmp_path / "out.yaml", "opencv", [*pair, pair[0]])
    assert not (tmp_path / "out.yaml").exists()


# ---------------------------------------------------------------------------------------------
# mrcal's splined model
# ---------------------------------------------------------------------------------------------

needs_mrcal = pytest.mark.skipif(unavailable_reason() is not None,
                                 reason=str(unavailable_reason()))
SPLINED = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6_fov_x_deg=200"
STEREOGRAPHIC = UnifiedCamera(width=640, height=480, fu=400.0, fv=400.0, u0=319.5, v0=239.5,
                              xi=1.0)  # mrcal's stereographic core with f = fu / 2


def _spline(seed: int = 0, scale: float = 0.01) -> list[float]:
    values = np.random.default_rng(seed).normal(0.0, scale, 96)
    return [200.0, 200.0, 319.5, 239.5, *values.tolist()]


def _plain(camera: MrcalCamera) -> MrcalCamera:
    """The bridge's own MrcalCamera (as a calibration gives it: no pixel_grid, no size)."""
    return MrcalCamera(camera.width, camera.height, camera.lensmodel, camera.intrinsics,
                       camera.cameramodel)


def _mrcal_written(tmp_path: Path, intrinsics: list[float]) -> Path:
    """A .cameramodel as mrcal itself writes it (Debian's mrcal, in its own Python)."""
    code = (f"import io, sys, numpy, mrcal\n"
            f"m = mrcal.cameramodel(intrinsics=({SPLINED!r}, numpy.array({intrinsics!r})), "
            f"imagersize=numpy.array([640, 480]), extrinsics_rt_fromref=numpy.zeros(6))\n"
            f"f = io.StringIO(); m.write(f); sys.stdout.write(f.getvalue())\n")
    proc = subprocess.run(["/usr/bin/python3", "-I", "-c", code], capture_output=True,
                          text=True, timeout=120, check=True)
    path = tmp_path / "splined.cameramodel"
    path.write_text(proc.stdout)
    return path


@needs_mrcal
def test_a_splined_camera_is_compared_over_a_pixel_grid_through_mrcal():
    zero = _plain(mrcal_camera(SPLINED, [200.0, 200.0, 319.5, 239.5] + [0.0] * 96, 640, 480))
    assert not hasattr(zero, "pixel_grid")
    # either side: the splined camera as the truth (its grid, its lift and projection) ...
    diff = projection_difference(STEREOGRAPHIC, zero)
    assert diff["max"] < 1e-9 and diff["uncovered_fraction"] == 0.0  # measured 1.4e-13 px
    assert len(diff["_pixels"]) == 160 * 120
    # ... or as the estimate; a spline away from zero shows as pixels
    assert projection_difference(zero, STEREOGRAPHIC)["max"] < 1e-9
    bent = _plain(mrcal_camera(SPLINED, _spline(), 640, 480))
    assert projection_difference(bent, zero)["mean"] > 0.1


@needs_mrcal
def test_a_splined_camera_is_written_as_json_and_read_back(tmp_path):
    camera = _plain(mrcal_camera(SPLINED, _spline(), 640, 480))
    path = write_camera_file(tmp_path / "splined.json", "json", camera)
    record = json.loads(path.read_text())
    assert record == {"model": "mrcal", "width": 640, "height": 480, "lensmodel": SPLINED,
                      "intrinsics": list(camera.intrinsics)}
    cf = read_camera_file(path)
    back = cf.camera().camera
    assert isinstance(back, MrcalFileCamera) and back.size == (640, 480)
    assert back.lensmodel == SPLINED and back.intrinsics == camera.intrinsics  # exactly
    assert cf.camera().held == (f"model mrcal, lensmodel {SPLINED}: intrinsics fx, fy, cx, cy "
                                "and 96 spline values")
    assert write_camera_file(tmp_path / "again.json", "json", cf).read_text() == \
        path.read_text()
    assert back.cameramodel == camera.cameramodel  # what mrcal is given: the same text
    # mrcal's lift is iterative (Newton): measured 1.4e-8 px between the two
    assert projection_difference(back, camera)["max"] < 1e-6
    # and as a .cameramodel, mrcal's own format
    model = write_camera_file(tmp_path / "splined.cameramodel", "mrcal", cf)
    assert read_camera_file(model).camera().camera.intrinsics == camera.intrinsics


@needs_mrcal
def test_a_splined_cameramodel_mrcal_wrote_is_read_shown_and_converted(tmp_path, capsys):
    path = _mrcal_written(tmp_path, _spline(1, 0.002))
    cf = read_camera_file(path)
    camera = cf.camera().camera
    assert isinstance(camera, MrcalFileCamera) and camera.lensmodel == SPLINED
    assert camera.intrinsics[:4] == (200.0, 200.0, 319.5, 239.5)
    assert main(["camera", "show", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"holds: lensmodel {SPLINED}: intrinsics fx, fy, cx, cy and 96 spline values" in out
    assert "model: mrcal (MrcalFileCamera)" in out and "  others     96 values" in out
    assert "field of view: " in out and "\n  kb4 " in out and "fitted from" in out
    out_json = tmp_path / "splined.json"
    assert main(["camera", "convert", str(path), "--to", "json", "--out", str(out_json)]) == 0
    assert "camera: mrcal, kept (omnisynth JSON holds it)" in capsys.readouterr().out
    assert json.loads(out_json.read_text())["intrinsics"] == list(camera.intrinsics)


BAD_SPLINED = [
    ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=4_Nx=8_Ny=6_fov_x_deg=200", 100,
     r"lensmodel: order=4; mrcal's splines have order 2 or 3"),
    ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=3_Ny=6_fov_x_deg=200", 40,
     r"lensmodel: Nx=3, Ny=6; an order-3 spline needs at least 4 knots"),
    ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6_fov_x_deg=0", 100,
     r"lensmodel: fov_x_deg=0; must be > 0 degrees"),
    ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6", 100,
     r"lensmodel: 'LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6' is not a splined model"),
    (SPLINED, 99, r"intrinsics: expected a list of 100 numbers \(fx, fy, cx, cy and 96 spline "
                  r"values"),
]


@pytest.mark.parametrize(("lens", "count", "message"), BAD_SPLINED,
                         ids=["order-4", "Nx-3", "fov-0", "no-fov", "99-values"])
def test_a_splined_configuration_mrcal_refuses_is_one_line(lens, count, message, tmp_path):
    text = repr({"lensmodel": lens, "intrinsics": [200.0] * count, "extrinsics": [0.0] * 6,
                 "imagersize": [640, 480]})
    path = tmp_path / "bad.cameramodel"
    path.write_text(text)
    with pytest.raises(ValidationError, match=message):
        read_camera_file(path)
    record = {"model": "mrcal", "width": 640, "height": 480, "lensmodel": lens,
              "intrinsics": [200.0] * count}
    (tmp_path / "bad.json").write_text(json.dumps(record))
    with pytest.raises(ValidationError, match=message):
        read_camera_file(tmp_path / "bad.json")


def test_a_splined_camera_where_mrcal_cannot_run_is_refused_naming_the_install(tmp_path,
                                                                               monkeypatch):
    monkeypatch.setenv("OMNISYNTH_MRCAL_PYTHON", sys.executable)  # the venv's: no mrcal
    path = tmp_path / "splined.cameramodel"
    path.write_text(repr({"lensmodel": SPLINED, "intrinsics": _spline(),
                          "extrinsics": [0.0] * 6, "imagersize": [640, 480]}))
    with pytest.raises(ValidationError, match=r"lensmodel LENSMODEL_SPLINED_STEREOGRAPHIC_"
                                              r".*: its projection needs mrcal \(mrcal is "
                                              r"unavailable: .*apt-get install -y mrcal"):
        read_camera_file(path)
