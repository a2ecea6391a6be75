"""render/exr.py: each compression a dataset format uses writes standard, lossless EXRs.

The RLE file is decoded here by the OpenEXR file layout itself (a single-part scanline file:
the magic and version, the header's attributes, one offset per line, each chunk's line number,
size and bytes; RLE's signed run counts, the byte-delta predictor, the split of even and odd
bytes), not by OpenEXR's reader, so a reader that follows the layout (tinyexr, OpenCV's
bundled OpenEXR, OpenEXR 3.3) gets the same floats.
"""

import struct

import cv2
import numpy as np
import pytest

from omnisynth.render.exr import COMPRESSIONS, exr_compression, read_exr, write_exr_file


def _layers(height: int = 20, width: int = 24) -> dict[str, np.ndarray]:
    """Float32 layers of each kind a frame has: noisy radiance, runs of zeros, a 0/1 mask,
    values whose bytes repeat (exercising both RLE's runs and its literals)."""
    rng = np.random.default_rng(5)
    noisy = rng.random((height, width), dtype=np.float32)
    zeros = np.zeros((height, width), np.float32)
    zeros[5:9, 3:20] = rng.normal(size=(4, 17)).astype(np.float32)
    mask = (rng.random((height, width)) > 0.3).astype(np.float32)
    return {"R": noisy, "G": noisy * np.float32(0.5), "B": zeros, "distance": -zeros,
            "valid": mask, "position.X": np.full((height, width), 1.5, np.float32)}


def _attributes(data: bytes) -> tuple[dict[str, tuple[str, bytes]], int]:
    """The header's attributes (name -> (type, value bytes)) and the offset after it."""
    assert data[:4] == b"\x76\x2f\x31\x01", "not an OpenEXR file"
    version = struct.unpack_from("<I", data, 4)[0]
    assert version & 0xFF == 2 and not version & 0x1E00, "not a single-part scanline file"
    at, attributes = 8, {}
    while data[at] != 0:
        name_end = data.index(b"\0", at)
        type_end = data.index(b"\0", name_end + 1)
        size = struct.unpack_from("<i", data, type_end + 1)[0]
        value_at = type_end + 5
        attributes[data[at:name_end].decode()] = (data[name_end + 1:type_end].decode(),
                                                  data[value_at:value_at + size])
        at = value_at + size
    return attributes, at + 1


def _channels(chlist: bytes) -> list[tuple[str, int]]:
    """(name, pixel type) of each channel of a ``chlist`` value, in file order."""
    at, out = 0, []
    while chlist[at] != 0:
        end = chlist.index(b"\0", at)
        pixel_type = struct.unpack_from("<i", chlist, end + 1)[0]
        out.append((chlist[at:end].decode(), pixel_type))
        at = end + 1 + 16  # pixel type, pLinear + 3 reserved, x and y sampling
    return out


def _unrle(packed: bytes, size: int) -> np.ndarray:
    """OpenEXR's RLE: a count byte c (signed); c < 0: the next -c bytes as they are; else the
    next byte c + 1 times."""
    out, at = bytearray(), 0
    while at < len(packed):
        count = struct.unpack_from("b", packed, at)[0]
        if count < 0:
            out += packed[at + 1:at + 1 - count]
            at += 1 - count
        else:
            out += packed[at + 1:at + 2] * (count + 1)
            at += 2
    assert len(out) == size
    return np.frombuffer(bytes(out), np.uint8)


def _unpredict(delta: np.ndarray) -> np.ndarray:
    """Undo the byte predictor (t[i] = t[i-1] + d[i] - 128, mod 256) and the split of the
    block's even bytes (first half) from its odd bytes (second half)."""
    t = (np.cumsum(delta.astype(np.int64) - 128) + 128) % 256  # t[0] = d[0]
    t = t.astype(np.uint8)
    half = (t.size + 1) // 2
    raw = np.empty_like(t)
    raw[0::2], raw[1::2] = t[:half], t[half:]
    return raw


def decode_rle_exr(data: bytes) -> dict[str, np.ndarray]:
    """Every channel (float32 only) of a single-part scanline RLE EXR, read by its layout."""
    attributes, at = _attributes(data)
    assert attributes["compression"] == ("compression", bytes([1])), "not RLE"
    x0, y0, x1, y1 = struct.unpack("<4i", attributes["dataWindow"][1])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    channels = _channels(attributes["channels"][1])
    assert all(t == 2 for _, t in channels), "a channel that is not FLOAT"
    offsets = struct.unpack_from(f"<{height}Q", data, at)  # RLE: one line a chunk
    line_bytes = 4 * width * len(channels)
    out = {name: np.empty((height, width), np.float32) for name, _ in channels}
    for offset in offsets:
        y, size = struct.unpack_from("<ii", data, offset)
        packed = data[offset + 8:offset + 8 + size]
        raw = (np.frombuffer(packed, np.uint8) if size == line_bytes
               else _unpredict(_unrle(packed, line_bytes)))
        line = raw.view("<f4").reshape(len(channels), width)
        for k, (name, _) in enumerate(channels):
            out[name][y - y0] = line[k]
    return out


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_each_compression_reads_back_bit_for_bit(tmp_path, compression):
    layers = _layers()
    path = tmp_path / "frame.exr"
    write_exr_file(path, layers, compression)
    assert exr_compression(path) == compression
    back = read_exr(path)
    assert sorted(back) == sorted(layers)
    for name, values in layers.items():
        assert back[name].tobytes() == values.tobytes(), name  # bits: -0.0 stays -0.0


def test_an_rle_exr_decodes_by_the_file_layout_alone(tmp_path):
    layers = _layers()
    path = tmp_path / "frame.exr"
    write_exr_file(path, layers, "rle")
    decoded = decode_rle_exr(path.read_bytes())
    assert sorted(decoded) == sorted(layers)
    for name, values in layers.items():
        assert decoded[name].tobytes() == values.tobytes(), name


def test_the_layout_decoder_sees_a_wrong_byte(tmp_path):
    """The decoder above is no echo of OpenEXR: a flipped byte in a chunk changes what it
    gives (or breaks the run structure)."""
    layers = _layers()
    path = tmp_path / "frame.exr"
    write_exr_file(path, layers, "rle")
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x40
    try:
        decoded = decode_rle_exr(bytes(data))
    except AssertionError:
        return
    assert any(decoded[n].tobytes() != v.tobytes() for n, v in layers.items())


def test_a_zip_exr_is_not_taken_for_rle(tmp_path):
    path = tmp_path / "frame.exr"
    write_exr_file(path, _layers(), "zip")
    with pytest.raises(AssertionError, match="not RLE"):
        decode_rle_exr(path.read_bytes())


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_opencv_reads_the_radiance_exactly(tmp_path, monkeypatch, compression):
    """Where this OpenCV reads EXR at all (its pip wheels may be built without OpenEXR), it
    reads R, G, B of every compression bit for bit."""
    monkeypatch.setenv("OPENCV_IO_ENABLE_OPENEXR", "1")
    layers = _layers()
    path = tmp_path / "frame.exr"
    write_exr_file(path, layers, compression)
    if not cv2.haveImageReader(str(path)):
        pytest.skip(f"OpenCV {cv2.__version__} here reads no EXR (built without OpenEXR)")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None and image.dtype == np.float32
    for k, name in enumerate("BGR"):
        assert image[..., k].tobytes() == layers[name].tobytes(), name
