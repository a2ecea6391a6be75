"""The image circle found from the images: a synthetic fisheye disc recovered to a pixel."""

import numpy as np

from omnisynth.validate.photos.image_circle import find_image_circle, fit_circle


def test_kasa_fit_is_exact_on_a_circle():
    t = np.linspace(0, 2 * np.pi, 50)
    cx, cy, r = fit_circle(np.stack([10 + 7 * np.cos(t), -3 + 7 * np.sin(t)], axis=1))
    assert abs(cx - 10) < 1e-9 and abs(cy + 3) < 1e-9 and abs(r - 7) < 1e-9


def test_a_disc_cut_by_the_image_edges_is_found():
    h, w = 360, 320
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(1)
    grays = []
    for _ in range(4):  # lit disc of radius 170 centred off the middle, cut left and right
        inside = (xx - 161.3) ** 2 + (yy - 175.8) ** 2 <= 170 ** 2
        grays.append(np.where(inside, rng.integers(60, 255, (h, w)), rng.integers(0, 4, (h, w))
                              ).astype(np.uint8))
    c = find_image_circle(grays)
    assert c.centre is not None
    # tolerance: the rim is pixelised (a boundary pixel is up to 0.5 px from the true circle)
    assert abs(c.centre[0] - 161.3) < 1.0 and abs(c.centre[1] - 175.8) < 1.0
    assert abs(c.radius - 170) < 1.0
    assert c.contains(np.array([[161.0, 175.0], [2.0, 2.0]])).tolist() == [True, False]


def test_an_image_lit_to_its_corners_has_no_circle():
    grays = [np.full((40, 50), 120, np.uint8)]
    c = find_image_circle(grays)
    assert c.centre is None and c.mask.all()


def test_one_image_with_dark_squares_inside_the_disc():
    """The rim is the lit region's outer contour: the outlines of a board's black squares
    inside the disc (which a single image leaves dark) are not part of it."""
    h, w = 360, 320
    yy, xx = np.mgrid[0:h, 0:w]
    image = np.where((xx - 160.0) ** 2 + (yy - 170.0) ** 2 <= 150 ** 2, 200, 2).astype(np.uint8)
    for k in range(6):  # black squares well inside the disc
        image[120 + 20 * (k % 2): 140 + 20 * (k % 2), 100 + 20 * k: 120 + 20 * k] = 2
    c = find_image_circle([image])
    assert abs(c.centre[0] - 160) < 1.0 and abs(c.centre[1] - 170) < 1.0
    assert abs(c.radius - 150) < 1.0
