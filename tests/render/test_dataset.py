"""The dataset folder: contents, checksums, resume, interruption, camera response."""

from __future__ import annotations

import json

import numpy as np
import pytest

from omnisynth.render.dataset import write_dataset
from omnisynth.render.dataset_folder import sha256_file
from omnisynth.render.dataset_format import EXR_CHANNELS, DatasetError
from omnisynth.render.exr import read_exr
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.response import apply_response
from omnisynth.render.spec_types import NoiseModel, Response
from tests.conftest import with_render
from tests.render.test_response import radiance_trials


@pytest.fixture
def small_spec(calib_spec):
    return with_render(calib_spec, spp=2)


def test_dataset_json_holds_the_truth(tmp_path, small_spec, mitsuba_llvm):
    data = write_dataset(small_spec, tmp_path, frame_limit=2)
    on_disk = json.loads((tmp_path / "dataset.json").read_text())
    assert on_disk == data
    cam = data["camera"]
    assert cam["model"] == "omnidir" and (cam["width"], cam["height"]) == (640, 480)
    assert cam["K"] == [[870.6, 0.0, 327.37], [0.0, 868.34, 231.87], [0.0, 0.0, 1.0]]
    assert cam["D"] == [0.0, 0.0, 0.0, 0.0] and cam["xi"] == 2.916
    assert cam["kalibr"]["intrinsics"] == [2.916, 870.6, 868.34, 327.37, 231.87]
    assert len(data["frames"]) == 2
    for frame in data["frames"]:
        t_cam_world = np.array(frame["T_cam_world"])
        assert np.allclose(t_cam_world @ np.array(frame["T_world_cam"]), np.eye(4))
        target = frame["targets"][0]
        assert target["id"] == "board" and len(target["object_points"]) == 48
        assert all(target["corners_valid"])  # the random views see the whole board
        for name in (frame["image"], frame["exr"]):
            assert data["files"][name] == sha256_file(tmp_path / name)
        layers = read_exr(tmp_path / frame["exr"])
        assert set(layers) == set(EXR_CHANNELS)
    assert data["spec"]["name"] == "orifl190_calib" and data["seed"] == 2007
    assert {"mitsuba", "drjit", "opencv", "numpy", "python"} <= set(data["software"])


def test_rerun_skips_complete_frames_and_redoes_damaged_ones(tmp_path, small_spec,
                                                             mitsuba_llvm):
    write_dataset(small_spec, tmp_path, frame_limit=3)
    png = tmp_path / "images" / "0001.png"
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "exr").iterdir()}
    png.write_bytes(png.read_bytes()[:100])  # a damaged file
    statuses = []
    write_dataset(small_spec, tmp_path, frame_limit=3,
                  progress=lambda done, total, status: statuses.append(status))
    assert statuses == ["started", "skipped", "skipped", "rendered"]  # complete ones first
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "exr").iterdir()}
    assert after["0000.exr"] == before["0000.exr"] and after["0002.exr"] == before["0002.exr"]
    data = json.loads((tmp_path / "dataset.json").read_text())
    assert data["files"]["images/0001.png"] == sha256_file(png)


def test_interrupted_run_leaves_no_complete_looking_frame(tmp_path, small_spec, mitsuba_llvm,
                                                          monkeypatch):
    original = FrameRenderer.render

    def failing(self, frame):
        if frame.index == 1:
            raise KeyboardInterrupt
        return original(self, frame)

    monkeypatch.setattr(FrameRenderer, "render", failing)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(small_spec, tmp_path, frame_limit=3)
    assert not (tmp_path / "dataset.json").exists()
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["0000.json"]
    assert not list(tmp_path.rglob("*.tmp*"))
    monkeypatch.setattr(FrameRenderer, "render", original)
    statuses = []
    write_dataset(small_spec, tmp_path, frame_limit=3,
                  progress=lambda done, total, status: statuses.append(status))
    assert statuses == ["started", "skipped", "rendered", "rendered"]


def test_another_spec_is_not_mixed_into_a_dataset(tmp_path, small_spec, room_spec,
                                                  mitsuba_llvm):
    write_dataset(small_spec, tmp_path, frame_limit=1)
    with pytest.raises(DatasetError, match="different spec.*--overwrite"):
        write_dataset(with_render(room_spec, spp=1), tmp_path, frame_limit=1)
    write_dataset(with_render(room_spec, spp=1), tmp_path, frame_limit=1, overwrite=True)


def _srgb_by_the_formula(linear):
    """IEC 61966-2-1, written out: 12.92 x up to 0.0031308, else 1.055 x^(1/2.4) - 0.055."""
    return np.where(linear <= 0.0031308, 12.92 * linear,
                    1.055 * np.power(np.maximum(linear, 0.0031308), 1 / 2.4) - 0.055)


def _response_by_the_formulas(linear, response, rng):
    """render.response's module docstring evaluated naively: numpy's normal(0, read_noise),
    the curve by np.where over the whole image, np.round (the implementation before the
    in-place one, whose bytes every earlier dataset has)."""
    signal = np.asarray(linear, dtype=np.float64) * response.exposure
    if response.noise is not None:
        electrons = rng.poisson(np.clip(signal, 0.0, None) * response.noise.full_well)
        noise = rng.normal(0.0, response.noise.read_noise, size=signal.shape)
        signal = (noise + electrons) / response.noise.full_well
    signal = np.clip(signal, 0.0, 1.0)
    if response.curve == "srgb":
        encoded = _srgb_by_the_formula(signal)
    elif response.curve == "gamma":
        encoded = np.power(signal, 1.0 / response.gamma)
    else:
        encoded = signal
    return np.round(encoded * 255.0).astype(np.uint8)


@pytest.mark.parametrize("response", [
    Response(),
    Response(exposure=1.0, curve="srgb", noise=NoiseModel(full_well=4000.0, read_noise=3.0)),
    Response(exposure=1.7, curve="gamma", gamma=2.2, noise=NoiseModel(1000.0, 5.0)),
    Response(exposure=0.5, curve="linear"),
    Response(exposure=3.0, curve="srgb", noise=NoiseModel(20000.0, 0.5)),
])
def test_the_response_gives_the_bytes_of_its_formulas(response, monkeypatch):
    # Random radiance with negatives, zeros (the image circle's outside) and values over 1, in
    # float32 (the renders) and float64, at odd sizes and across the curve's bands (a band of
    # 1000 values here): the in-place response must equal the formulas value for value.
    from omnisynth.render import response as module

    monkeypatch.setattr(module, "RESPONSE_BLOCK_PX", 1000)
    for trial, linear in radiance_trials():
        assert np.array_equal(apply_response(linear, response, np.random.default_rng(trial),
                                             version=1),  # format 1's rule: formulas above
                              _response_by_the_formulas(linear, response,
                                                        np.random.default_rng(trial)))
    # every 8-bit threshold of the curve, densely (no noise: the signal is the radiance)
    sweep = np.linspace(0.0, 1.0, 600_000).reshape(-1, 1, 3)
    clean = Response(exposure=1.0, curve=response.curve, gamma=response.gamma)
    assert np.array_equal(apply_response(sweep, clean, None, version=1),
                          _response_by_the_formulas(sweep, clean, None))


def test_response_curve_and_seeded_noise():
    linear = np.full((200, 200, 3), 0.2)
    clean = apply_response(linear, Response(), np.random.default_rng(0))
    assert np.all(clean == round(255 * float(_srgb_by_the_formula(np.array(0.2)))))
    noisy_response = Response(noise=NoiseModel(full_well=1000.0, read_noise=5.0), curve="linear")
    a = apply_response(linear, noisy_response, np.random.default_rng(1))
    b = apply_response(linear, noisy_response, np.random.default_rng(1))
    assert np.array_equal(a, b)
    # Poisson-Gaussian: variance of the signal = L / full_well + (read / full_well)^2
    expected_std = np.sqrt(0.2 / 1000 + (5 / 1000) ** 2) * 255
    assert abs(a.astype(float).std() - expected_std) < 0.05 * expected_std
    assert abs(a.astype(float).mean() - 0.2 * 255) < 0.5


# ---------------------------------------------------------------------------------------------
# rigs (issue 22): one folder per camera, frames pose-major, each camera's random stream
# ---------------------------------------------------------------------------------------------


def _rig_spec(**changes):
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import rig_data

    return parse_spec(rig_data(**changes))


@pytest.fixture(scope="module")
def rig_base(tmp_path_factory, mitsuba_llvm):
    """tests/render/test_spec_cameras.py's two-camera rig (64x48 and 48x40), 2 poses, 1 spp."""
    out = tmp_path_factory.mktemp("rig") / "ds"
    write_dataset(_rig_spec(), out)
    return out


@pytest.fixture
def rig(rig_base, tmp_path):
    import shutil

    out = tmp_path / "rig"
    shutil.copytree(rig_base, out)
    return out


def _mtimes(root):
    return {p.relative_to(root).as_posix(): p.stat().st_mtime_ns for p in root.rglob("*")
            if p.is_file()}


def test_a_rig_dataset_has_one_folder_per_camera_and_pose_major_frames(rig_base):
    from PIL import Image

    from omnisynth.validate.dataset.verify import verify_dataset

    data = json.loads((rig_base / "dataset.json").read_text())
    assert sorted(p.name for p in rig_base.iterdir()) == [
        "README.md", "contact_sheet.png", "dataset.json", "left", "right"]  # no images/ at top
    for camera in ("left", "right"):
        assert sorted(p.name for p in (rig_base / camera).iterdir()) == ["exr", "frames",
                                                                         "images"]
        for sub, ext in (("images", "png"), ("exr", "exr"), ("frames", "json")):
            assert sorted(p.name for p in (rig_base / camera / sub).iterdir()) == [
                f"0000.{ext}", f"0001.{ext}"]
    assert [(f["camera"], f["id"]) for f in data["frames"]] == [
        ("left", "0000"), ("right", "0000"), ("left", "0001"), ("right", "0001")]
    rig_record = {c["name"]: c for c in data["rig"]["cameras"]}
    assert list(rig_record) == ["left", "right"] and data["camera"] == rig_record["left"]["camera"]
    assert all(c["folder"] == c["name"] for c in rig_record.values())
    for frame in data["frames"]:
        camera = rig_record[frame["camera"]]
        assert frame["image"] == f"{frame['camera']}/images/{frame['id']}.png"
        assert frame["exr"] == f"{frame['camera']}/exr/{frame['id']}.exr"
        assert np.allclose(np.array(frame["T_world_rig"]) @ np.array(camera["T_rig_cam"]),
                           frame["T_world_cam"], atol=1e-12)
        with Image.open(rig_base / frame["image"]) as img:
            assert img.size == (camera["camera"]["width"], camera["camera"]["height"])
        assert read_exr(rig_base / frame["exr"])["R"].shape == (camera["camera"]["height"],
                                                                camera["camera"]["width"])
        sidecar = json.loads((rig_base / frame["camera"] / "frames" /
                              f"{frame['id']}.json").read_text())
        assert {k: v for k, v in sidecar.items() if k not in ("sha256", "run_key")} == frame
    same_pose = [f["T_world_rig"] for f in data["frames"] if f["id"] == "0001"]
    assert same_pose[0] == same_pose[1]  # both cameras of a pose share the rig's pose
    assert verify_dataset(rig_base) == []


def test_a_rig_resumes_only_the_frame_whose_file_was_deleted(rig):
    (rig / "right" / "frames" / "0001.json").unlink()
    before = _mtimes(rig)
    statuses = []
    write_dataset(_rig_spec(), rig,
                  progress=lambda done, total, status: statuses.append((status, total)))
    assert statuses == [("started", 4)] + [("skipped", 4)] * 3 + [("rendered", 4)]
    after = _mtimes(rig)
    changed = {name for name in before if after.get(name) != before[name]}
    records = {"dataset.json", "README.md", "contact_sheet.png"}  # rewritten when they differ
    assert changed - records == {"right/images/0001.png", "right/exr/0001.exr"}
    assert after["right/frames/0001.json"]  # written again


def test_overwrite_removes_the_frames_of_a_camera_the_new_rig_lacks(rig):
    from tests.render.test_spec_cameras import LEFT

    with pytest.raises(Exception, match=r"right"):  # without --overwrite: refused, untouched
        write_dataset(_rig_spec(cameras=[LEFT]), rig)
    assert (rig / "right" / "images" / "0000.png").is_file()
    write_dataset(_rig_spec(cameras=[LEFT], count=1), rig, overwrite=True)
    assert not (rig / "right").exists()  # its frames removed, then its emptied folders
    assert sorted(p.relative_to(rig).as_posix() for p in (rig / "left").rglob("*.*")) == [
        "left/exr/0000.exr", "left/frames/0000.json", "left/images/0000.png"]
    write_dataset(_rig_spec(cameras=[LEFT], count=1), rig)  # resumable without --overwrite


def test_overwrite_between_one_camera_and_a_rig_leaves_no_stale_frames(tmp_path, mitsuba_llvm):
    from omnisynth.render.spec import parse_spec
    from omnisynth.validate.dataset.verify import verify_dataset
    from tests.render.test_spec_cameras import one_camera_data

    out = tmp_path / "ds"
    one = parse_spec({**one_camera_data(), "views": {**one_camera_data()["views"], "count": 1}})
    write_dataset(one, out)
    write_dataset(_rig_spec(count=1), out, overwrite=True)
    assert not any((out / sub).exists() for sub in ("images", "exr", "frames"))
    assert verify_dataset(out) == []
    write_dataset(one, out, overwrite=True)  # and back
    assert not (out / "left").exists() and not (out / "right").exists()
    assert verify_dataset(out) == []


@pytest.mark.parametrize("where", ["left/notes.txt", "left/images/notes.txt",
                                   "right/frames/x.json"])
def test_a_foreign_file_in_a_camera_folder_is_refused(rig, where):
    (rig / where).write_text("mine")
    before = _mtimes(rig)
    with pytest.raises(Exception, match=where.replace(".", r"\.")) as err:
        write_dataset(_rig_spec(), rig)
    assert "did not write" in str(err.value) and "\n" not in str(err.value)
    assert _mtimes(rig) == before


def test_a_locked_rig_folder_is_refused(rig):
    import subprocess
    import sys

    from omnisynth.core.locking import FolderLockedError

    holder = subprocess.Popen(
        [sys.executable, "-c", "import time; from omnisynth.core import locking; "
         f"locking.acquire({str(rig)!r}); locking.record_writer({str(rig)!r}); "
         "print('held', flush=True); time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        (rig / "right" / "frames" / "0001.json").unlink()  # something to do
        before = _mtimes(rig)
        with pytest.raises(FolderLockedError, match=str(holder.pid)):
            write_dataset(_rig_spec(), rig)
        assert _mtimes(rig) == before
    finally:
        holder.kill()
        holder.wait()


def test_frames_n_counts_rig_poses(tmp_path, mitsuba_llvm):
    data = write_dataset(_rig_spec(count=3), tmp_path / "ds", frame_limit=2)
    assert [(f["camera"], f["id"]) for f in data["frames"]] == [
        ("left", "0000"), ("right", "0000"), ("left", "0001"), ("right", "0001")]


def test_each_camera_of_a_pose_has_its_own_noise_stream(rig_base):
    from PIL import Image

    from omnisynth.render.exr import read_exr_rgb

    spec = _rig_spec()
    for frame in json.loads((rig_base / "dataset.json").read_text())["frames"]:
        ordinal = ["left", "right"].index(frame["camera"])
        index = int(frame["id"])
        rgb = read_exr_rgb(rig_base / frame["exr"])[1]
        png = np.asarray(Image.open(rig_base / frame["image"]))

        def noisy(stream, rgb=rgb):
            return apply_response(rgb, spec.response, np.random.default_rng([spec.seed, stream]))

        assert np.array_equal(noisy(index * 2 + ordinal), png)  # render.scene.frame_stream
        if ordinal:  # the pose's index alone (the first camera's stream) is another draw
            assert not np.array_equal(noisy(index), png)


def test_a_one_camera_spec_keeps_its_layout_streams_and_run_key(tmp_path, mitsuba_llvm,
                                                                 monkeypatch):
    from omnisynth.render import dataset_format
    from omnisynth.render.scene import build_frames
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import one_camera_data

    spec = parse_spec(one_camera_data())
    frames = build_frames(spec)
    assert [f.stream for f in frames] == [f.index for f in frames]  # the stream before rigs
    assert [f.key for f in frames] == ["0000", "0001"]
    real_dumps = dataset_format.json.dumps

    def payload(rig_spec):
        """The object run_key hashes (json.dumps's argument) for ``rig_spec``."""
        seen = []
        monkeypatch.setattr(dataset_format.json, "dumps",
                            lambda obj, **kw: seen.append(obj) or real_dumps(obj, **kw))
        dataset_format.run_key(rig_spec, {"omnisynth": "x"}, [f.T_world_cam for f in frames])
        monkeypatch.undo()
        return seen[-1]

    assert "rig" not in payload(spec) and "camera" in payload(spec)  # the key's old payload
    assert [c["name"] for c in payload(_rig_spec())["rig"]] == ["left", "right"]
    data = write_dataset(spec, tmp_path / "one")
    assert "rig" not in data
    for frame in data["frames"]:
        assert "camera" not in frame and "T_world_rig" not in frame
        assert (frame["image"], frame["exr"]) == (f"images/{frame['id']}.png",
                                                  f"exr/{frame['id']}.exr")
        assert (tmp_path / "one" / "frames" / f"{frame['id']}.json").is_file()


# ---------------------------------------------------------------------------------------------
# an IMU (issue 23): imu0/data.csv and imu0/truth.csv, listed, kept on a rerun, owned
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def imu_base(tmp_path_factory, mitsuba_llvm):
    """tests/render/test_spec_imu.py's spline sequence: 3 frames at 64x48, 1 spp, the IMU at
    200 Hz over its 0.2 s, noise free (with biases), so its truth is the spline's."""
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    table = {"rate_hz": 200.0, "position": [0.01, -0.02, 0.03], "rotation_deg": [0, 90, 0],
             "accel_bias": [0.1, -0.2, 0.05], "gyro_bias": [0.01, 0.0, -0.02]}
    spec = parse_spec(imu_data(table))
    out = tmp_path_factory.mktemp("imu") / "ds"
    write_dataset(spec, out)
    return out, spec


def test_an_imu_dataset_lists_its_files_and_matches_the_splines_poses(imu_base):
    from omnisynth.core.geometry import quaternion_to_rotation

    out, spec = imu_base
    data = json.loads((out / "dataset.json").read_text())
    imu = data["imu"]
    for name in ("imu0/data.csv", "imu0/truth.csv"):
        assert data["files"][name] == imu["sha256"][name] == sha256_file(out / name)
    assert imu["samples"] == 41 and imu["rate_hz"] == 200.0
    truth = np.loadtxt(out / "imu0/truth.csv", delimiter=",", comments="#")
    measured = np.loadtxt(out / "imu0/data.csv", delimiter=",", comments="#")
    stamps = [f["timestamp_ns"] for f in data["frames"]]
    assert stamps == [0, 100_000_000, 200_000_000]
    t_rig_imu = np.array(imu["T_rig_imu"])
    for frame in data["frames"]:
        pose = np.array(frame["T_world_cam"])  # one camera: the rig's pose is the camera's
        np.testing.assert_array_equal(
            pose, spec.views.spline.poses([frame["timestamp_ns"]])[0])
        row = truth[truth[:, 0] == frame["timestamp_ns"]][0]  # the IMU sample at the frame
        t_world_imu = pose @ t_rig_imu
        np.testing.assert_allclose(row[7:10], t_world_imu[:3, 3], atol=1e-14)
        np.testing.assert_allclose(quaternion_to_rotation(row[10:14]), t_world_imu[:3, :3],
                                   atol=1e-14)
        rig_v = np.array(frame["v_world_rig"])
        lever = pose[:3, :3] @ np.cross(frame["omega_rig"], t_rig_imu[:3, 3])
        np.testing.assert_allclose(row[14:17], rig_v + lever, atol=1e-14)
    # noise free: measured = truth + the initial biases (no random walk)
    np.testing.assert_allclose(measured[:, 1:4], truth[:, 1:4] + [0.01, 0.0, -0.02], atol=1e-15)
    np.testing.assert_allclose(measured[:, 4:7], truth[:, 4:7] + [0.1, -0.2, 0.05], atol=1e-14)


def test_an_imu_dataset_reruns_without_rewriting_and_repairs_its_files(imu_base, tmp_path):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(imu_base[0], out)
    before = _mtimes(out)
    write_dataset(imu_base[1], out)
    after = _mtimes(out)
    assert {k: v for k, v in after.items() if k != "dataset.json"} == {
        k: v for k, v in before.items() if k != "dataset.json"}
    (out / "imu0/truth.csv").write_text("edited\n")
    write_dataset(imu_base[1], out)
    assert sha256_file(out / "imu0/truth.csv") == json.loads(
        (out / "dataset.json").read_text())["files"]["imu0/truth.csv"]


def test_a_foreign_file_in_the_imu_folder_is_refused_and_overwrite_drops_an_old_imu(
        imu_base, tmp_path):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(imu_base[0], out)
    (out / "imu0" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match=r"holds files omnisynth did not write \(imu0/notes"):
        write_dataset(imu_base[1], out)
    (out / "imu0" / "notes.txt").unlink()
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    data = imu_data()
    del data["imu"]
    write_dataset(parse_spec(data), out, overwrite=True)
    assert not (out / "imu0").exists()
    assert "imu" not in json.loads((out / "dataset.json").read_text())
