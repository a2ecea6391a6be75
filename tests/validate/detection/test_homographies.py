"""The batched homographies are OpenCV's: cv2.findHomography(src, dst, 0), one set at a time."""

import cv2
import numpy as np

from omnisynth.validate.detection.homographies import fit_homographies, transform


def _sets(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """n sets of k points on a fisheye-like warp: a perspective map plus a radial bend, so
    no homography fits exactly (as on a real board's neighbourhood) plus 0.3 px noise."""
    src = rng.uniform(50, 600, (n, k, 2))
    h0 = np.array([[1.1, 0.1, 30], [0.05, 0.9, -20], [2e-4, -1e-4, 1]])
    q = src @ h0[:, :2].T + h0[:, 2]
    dst = q[..., :2] / q[..., 2:]
    r2 = np.sum((dst - 320) ** 2, axis=2, keepdims=True)
    dst = 320 + (dst - 320) * (1 - 2e-7 * r2) + rng.normal(0, 0.3, dst.shape)
    return src, dst


def test_batched_fits_reach_opencvs_least_squares_homography():
    """Each fit maps its fitted points within 1e-3 px of OpenCV's, and its squared
    reprojection error is never larger: OpenCV stops its Levenberg-Marquardt at its own
    tolerance, Gauss-Newton here runs to the optimum (measured: 4e-4 px apart at most)."""
    rng = np.random.default_rng(0)
    src, dst = _sets(rng, 60, 9)
    mask = np.ones((60, 9), dtype=bool)
    mask[:20, 5:] = False  # sets of 5 (and 4, below) as at a board's edge and corner
    mask[20:30, 4:] = False
    h, ok = fit_homographies(src, dst, mask)
    assert ok.all()
    for i in range(60):
        s, d = src[i][mask[i]], dst[i][mask[i]]
        reference, _ = cv2.findHomography(s, d, 0)
        ours = cv2.perspectiveTransform(src[i].reshape(-1, 1, 2), h[i]).reshape(-1, 2)
        theirs = cv2.perspectiveTransform(src[i].reshape(-1, 1, 2), reference).reshape(-1, 2)
        assert np.abs(ours[mask[i]] - theirs[mask[i]]).max() < 1e-3  # where they were fitted
        ours_rss = np.sum((ours[mask[i]] - d) ** 2)
        theirs_rss = np.sum((theirs[mask[i]] - d) ** 2)
        assert ours_rss <= theirs_rss + 1e-9
    np.testing.assert_allclose(transform(h, src[:, 0]), np.stack(
        [cv2.perspectiveTransform(src[i, :1].reshape(1, 1, 2), h[i]).reshape(2)
         for i in range(60)]), atol=1e-9)


def test_sets_with_fewer_than_four_pairs_or_no_spread_are_refused():
    rng = np.random.default_rng(1)
    src, dst = _sets(rng, 3, 6)
    mask = np.ones((3, 6), dtype=bool)
    mask[0, 3:] = False  # three pairs
    src[1] = src[1, :1]  # one point six times: no homography
    h, ok = fit_homographies(src, dst, mask)
    assert ok.tolist() == [False, False, True]
    assert np.isnan(h[:2]).all() and np.isfinite(h[2]).all()
