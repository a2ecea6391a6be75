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
