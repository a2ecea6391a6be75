"""BoofCV's 200-degree fisheye chessboard photographs, for the tests that need real images.

26 JPEGs of 640 x 720 px (BoofCV-Data, example/calibration/fisheye/chessboard, CC BY 4.0,
Peter Abeles; tests/data/real/README.md), a board of 6 x 4 inner corners: OpenCV's
patternSize (4, 6). They are not committed: they are read from the steering repo's copy
beside this checkout (../shared/real_fisheye/), or from tests/data/real/boofcv_chessboard/
should they ever be there, and checked against the hashes there (SHA256SUMS); a test that
needs them is skipped where they are absent or differ, since its bounds were measured on these
files. The square size is not documented; 0.03 m is assumed, which scales only the poses.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from omnisynth.validate.detection.registry import find_corners
from omnisynth.validate.records import View

ROOT = Path(__file__).resolve().parents[3]
HERE = ROOT / "tests" / "data" / "real" / "boofcv_chessboard"
FOLDERS = (HERE, (ROOT.parent / "shared" / "real_fisheye" / "lessthanoptimal__BoofCV-Data"
                  / "chessboard").resolve())
COLS, ROWS = 4, 6
SQUARE_M = 0.03
WIDTH, HEIGHT = 640, 720


def _expected() -> dict[str, str]:
    """File name -> SHA-256 from SHA256SUMS (empty where it is missing)."""
    sums = HERE / "SHA256SUMS"
    if not sums.is_file():
        return {}
    pairs = (line.split() for line in sums.read_text().splitlines() if line.strip())
    return {name: digest for digest, name in pairs}


def images() -> list[Path]:
    """The photographs, by number (1.jpg ... 26.jpg); the test is skipped without them."""
    expected = _expected()
    for folder in FOLDERS:
        found = sorted(folder.glob("*.jpg"), key=lambda p: (len(p.stem), p.stem))
        if not found:
            continue
        differ = [p.name for p in found if p.name in expected
                  and hashlib.sha256(p.read_bytes()).hexdigest() != expected[p.name]]
        if differ:
            pytest.skip(f"BoofCV's photographs in {folder} differ from SHA256SUMS: "
                        f"{', '.join(differ)}")
        return found
    pytest.skip("BoofCV's chessboard photographs are not here "
                f"({' or '.join(str(f) for f in FOLDERS)})")


def gray(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def object_points() -> np.ndarray:
    """The board's corners (N, 3) in metres, row-major in the detector's order, z = 0."""
    jj, ii = np.mgrid[0:ROWS, 0:COLS]
    return np.stack([ii.ravel() * SQUARE_M, jj.ravel() * SQUARE_M, np.zeros(COLS * ROWS)],
                    axis=1)


def views(detector: str) -> list[View]:
    """A view per photograph where ``detector`` finds the board and its grid is consistent."""
    out = []
    for path in images():
        corners = find_corners(gray(path), COLS, ROWS, detector)
        if corners is not None:
            out.append(View(path.stem, object_points(), corners.reshape(-1, 2)))
    return out
