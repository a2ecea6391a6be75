"""Which files a calibrate run reads and how: any depth and colour to 8-bit grey, truncated
JPEGs refused, sizes that differ refused."""

import cv2
import numpy as np
import pytest

from omnisynth.validate.errors import ValidationError
from omnisynth.validate.photos.images import (
    UnreadableImageError,
    collect_images,
    common_size,
    read_photo,
)


def _write(path, image, ext=".png"):
    path.write_bytes(cv2.imencode(ext, image)[1].tobytes())
    return path


def test_folders_files_and_globs_sorted_as_numbers(tmp_path):
    for n in (10, 2, 1):
        _write(tmp_path / f"{n}.png", np.zeros((4, 5), np.uint8))
    (tmp_path / "notes.txt").write_text("x")
    names = [p.name for p in collect_images([tmp_path])]
    assert names == ["1.png", "2.png", "10.png"]
    assert [p.name for p in collect_images([str(tmp_path / "1*.png"), tmp_path / "1.png"])] \
        == ["1.png", "10.png"]  # a file named twice is read once
    with pytest.raises(ValidationError, match="no such file"):
        collect_images([tmp_path / "none*.jpg"])


def test_16_bit_and_colour_become_8_bit_grey(tmp_path):
    deep = np.full((6, 7), 257 * 200, np.uint16)
    assert (read_photo(_write(tmp_path / "d.png", deep)).gray == 200).all()
    colour = np.zeros((6, 7, 3), np.uint8)
    colour[..., 2] = 255  # red in OpenCV's BGR: 0.299 * 255
    assert (read_photo(_write(tmp_path / "c.png", colour)).gray == 76).all()


def test_a_truncated_jpeg_is_refused_not_read_half_grey(tmp_path):
    image = np.random.default_rng(0).integers(0, 255, (256, 256), dtype=np.uint8)
    data = cv2.imencode(".jpg", image)[1].tobytes()
    (tmp_path / "t.jpg").write_bytes(data[:len(data) // 2])
    assert cv2.imread(str(tmp_path / "t.jpg")) is not None  # what OpenCV alone would do
    with pytest.raises(UnreadableImageError, match="truncated JPEG"):
        read_photo(tmp_path / "t.jpg")


def test_mixed_sizes_name_the_odd_ones(tmp_path):
    photos = [read_photo(_write(tmp_path / f"{n}.png", np.zeros(s, np.uint8)))
              for n, s in (("a", (4, 5)), ("b", (4, 5)), ("c", (6, 5)))]
    with pytest.raises(ValidationError, match=r"2 images are 5x4, c.png .*5x6"):
        common_size(photos)
    assert common_size(photos[:2]) == (5, 4)
