"""render/encode.py's PNG of a frame with the sensor's fixed pattern: each camera of a rig has
its own pattern (one sensor per camera), and a one-camera dataset's bytes are those it had
before patterns were per camera."""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import pytest

from omnisynth.render.encode import pattern_camera, png_bytes
from omnisynth.render.response import apply_response
from omnisynth.render.spec import parse_spec
from tests.render.test_spec_cameras import LEFT, one_camera_data, rig_data

FIXED = {"curve": "linear", "noise": {"full_well": 2000.0, "read_noise": 2.0},
         "fixed_pattern": {"prnu": 0.05, "dsnu": 20.0}}
"""A linear curve (no pow: the bytes are the same on every CPU) with noise and a fixed
pattern."""
BAYER = {None: None, "raw": {"pattern": "RGGB", "output": "raw"},
         "bilinear": {"pattern": "GBRG", "output": "bilinear"}}

GOLDEN = {  # sha256 of png_bytes at commit b50ab6f (before per-camera patterns), streams 0, 1
    None: ("4e265ea832369fe38eec35c8dc39aa053bb5632f402c2aabbf37b61720ad6b89",
           "9de51a3a4add87459ee065260776456e4be19c7d259e91e71c95711db7db3c98"),
    "raw": ("b7e0351933534a584e642745fc1e04a8ebce8d8854834ce130d98d59caf41585",
            "b13d796a96fea5288253df7b3f558a587e7118c66e74deddaa7574f1af2aec8d"),
    "bilinear": ("7149d5bb1b1114c1a8eb7d4f2d4ff1a3ce8b6642b3a818a85ee14016fd65f60f",
                 "200b79e3d481b423e0ab460c2dd24915c02d33bdd6f9c820609bae8070828798"),
}
"""Recorded by running this file's :func:`_layers` and specs through png_bytes of the code as it
was at b50ab6f (render/response.py seeded the pattern (spec seed, FIXED_PATTERN_STREAM) for
every camera), before the change."""


def _layers(seed: int, value: float | None = None) -> dict[str, np.ndarray]:
    """64 x 48 linear RGB: uniform ``value``, or PCG64(seed)'s uniform floats x 0.8."""
    if value is None:
        rgb = np.random.default_rng(seed).random((48, 64, 3), dtype=np.float32)
        rgb *= np.float32(0.8)
    else:
        rgb = np.full((48, 64, 3), value, dtype=np.float32)
    return {"RGB": rgb, "R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2]}


def _response(bayer: str | None, base: dict = FIXED) -> dict:
    response = dict(base)
    if BAYER[bayer] is not None:
        response["bayer"] = BAYER[bayer]
    return response


def _twin_rig(response: dict):
    """rig_data's LEFT and a second 64 x 48 camera of the same intrinsics beside it."""
    data = rig_data([LEFT, dict(LEFT, name="twin", position=[0.05, 0.0, 0.0])])
    data["response"] = response
    return parse_spec(data)


@pytest.mark.parametrize("bayer", list(BAYER))
def test_a_one_camera_png_and_a_rigs_first_camera_keep_their_bytes(bayer):
    data = one_camera_data()
    data["response"] = _response(bayer)
    one, rig = parse_spec(data), _twin_rig(_response(bayer))
    for stream, golden in enumerate(GOLDEN[bayer]):
        assert hashlib.sha256(png_bytes(one, stream, _layers(stream))).hexdigest() == golden
    # the rig's first camera (streams 0, 2: poses 0 and 1) keeps the pattern of seed 3 too
    assert png_bytes(rig, 0, _layers(0)) == png_bytes(one, 0, _layers(0))
    assert png_bytes(rig, 1, _layers(1)) != png_bytes(one, 1, _layers(1))  # camera 1 now


def test_the_pattern_camera_is_the_streams_place_in_the_rig():
    rig = _twin_rig(FIXED)
    assert [pattern_camera(rig, s) for s in range(6)] == [0, 1, 0, 1, 0, 1]
    data = one_camera_data()
    data["response"] = FIXED
    assert {pattern_camera(parse_spec(data), s) for s in range(5)} == {0}
    layers = _layers(5)
    for camera in (0, 1):  # stream 3 is pose 1 of camera 1: its pattern, not camera 0's
        image = apply_response(layers["RGB"], rig.response, np.random.default_rng([3, 3]),
                               pattern_seed=3, pattern_camera=camera)
        same = cv2.imencode(".png", image[..., ::-1])[1].tobytes() == png_bytes(rig, 3, layers)
        assert same == (camera == 1)


def test_two_rig_cameras_of_one_size_have_their_own_fixed_pattern():
    """A uniform grey at a well so deep that the shot and read noise are far below a level
    (full well 1e9 e-: sigma = sqrt(0.5 / 1e9) of the well, 0.006 of a level) while the PRNU
    is 5 % (6 levels): each camera's two poses give the same pattern (correlation near 1), the
    two cameras independent ones (correlation near 0: its spread over 3072 pixels is
    1 / sqrt(3072) = 0.018, so 0.2 is 11 of those)."""
    response = {"curve": "linear", "noise": {"full_well": 1e9, "read_noise": 0.0},
                "fixed_pattern": {"prnu": 0.05}}
    rig = _twin_rig(response)
    grey = _layers(0, 0.5)

    def image(stream: int) -> np.ndarray:
        pixels = cv2.imdecode(np.frombuffer(png_bytes(rig, stream, grey), np.uint8),
                              cv2.IMREAD_UNCHANGED).astype(np.float64)[..., 0]
        return (pixels - pixels.mean()).ravel()

    def correlation(a: int, b: int) -> float:
        return float(np.corrcoef(image(a), image(b))[0, 1])

    assert correlation(0, 2) > 0.95 and correlation(1, 3) > 0.95  # a camera's poses 0, 1
    assert abs(correlation(0, 1)) < 0.2 and abs(correlation(2, 3)) < 0.2  # two cameras


def test_a_bad_pattern_camera_is_one_line():
    linear = np.full((4, 4, 3), 0.5, dtype=np.float32)
    response = parse_spec({**one_camera_data(), "response": FIXED}).response
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=r"^pattern_camera: must be the camera's place"):
            apply_response(linear, response, np.random.default_rng(0), pattern_seed=1,
                           pattern_camera=bad)


# -- dataset format 3: RLE EXRs, format 2's PNGs ----------------------------------------------


def _frame_layers() -> dict[str, np.ndarray]:
    """_layers' radiance with every geometry layer of a frame (EXR_CHANNELS)."""
    from omnisynth.render.dataset_format import EXR_CHANNELS

    layers = _layers(4)
    rng = np.random.default_rng(9)
    for name in EXR_CHANNELS[3:]:
        layers[name] = np.where(rng.random((48, 64)) > 0.5, rng.normal(size=(48, 64)),
                                0.0).astype(np.float32)
    return layers


@pytest.mark.parametrize(("version", "compression"), [(1, "zip"), (2, "zip"), (3, "rle")])
def test_each_formats_exr_has_its_compression_and_the_same_values(tmp_path, version,
                                                                  compression):
    from omnisynth.render.dataset_format import EXR_CHANNELS, EXR_COMPRESSION
    from omnisynth.render.encode import exr_bytes
    from omnisynth.render.exr import exr_compression, read_exr

    assert EXR_COMPRESSION[version] == compression
    layers = _frame_layers()
    path = tmp_path / "frame.exr"
    path.write_bytes(exr_bytes(layers, version=version))
    assert exr_compression(path) == compression
    back = read_exr(path)
    assert sorted(back) == sorted(EXR_CHANNELS)
    for name in EXR_CHANNELS:
        assert back[name].tobytes() == np.ascontiguousarray(layers[name]).tobytes(), name


def test_format_3_writes_rle_and_format_2s_png():
    from omnisynth.render.dataset_format import FORMAT_VERSION, FORMAT_VERSIONS, response_rule
    from omnisynth.render.encode import encode_frame, exr_bytes

    assert FORMAT_VERSION == 3 and FORMAT_VERSIONS == (1, 2, 3)
    assert [response_rule(v) for v in FORMAT_VERSIONS] == [1, 2, 2]
    data = one_camera_data()
    data["response"] = {"curve": "srgb", "noise": {"full_well": 2000.0, "read_noise": 2.0}}
    spec = parse_spec(data)
    layers = _frame_layers()
    three, two = encode_frame(spec, 1, layers), encode_frame(spec, 1, layers, version=2)
    assert three["png"] == two["png"] == png_bytes(spec, 1, layers, version=2)
    assert three["png"] != png_bytes(spec, 1, layers, version=1)  # the Poisson rule's noise
    assert three["exr"] == exr_bytes(layers, version=3) != two["exr"]
