"""Is our solver's projection uncertainty honest? Seeded noise trials on exact projections.

Each trial: the calibration spec's board at 20 random poses seen by the paper's camera,
exact projections plus N(0, sigma^2) noise, calibrated by our solver (distortion fixed, or
every parameter free), the uncertainty map computed (validate.solver.uncertainty) and the
board-aligned true error e(p) compared with it (validate.metrics.uncertainty). Printed: the share of
pixels within 1 and 2 predicted sigmas (Mahalanobis), over the pixels inside the corners'
hulls ("seen") and over the whole image circle, as the mean over trials with its standard
error, beside the Gaussian rates 0.393 and 0.865; and the mean predicted sigma against the
RMS of the true error.
Run: ``.venv/bin/python bench/uncertainty_honesty.py [--trials 100] [--sigma 0.3]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from omnisynth.render.cameras import ORIFL190  # noqa: E402
from omnisynth.validate.metrics.uncertainty import (  # noqa: E402
    GAUSSIAN_WITHIN_1_SIGMA,
    GAUSSIAN_WITHIN_2_SIGMA,
    board_aligned_errors,
    mahalanobis_squared,
    seen_mask,
)
from omnisynth.validate.solver.calibration import PRESETS, calibrate, refine  # noqa: E402
from omnisynth.validate.solver.uncertainty import solver_uncertainty  # noqa: E402
from tests.synthetic import synthetic_views  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--sigma", type=float, default=0.3)
    args = parser.parse_args()
    print(f"{args.trials} trials, sigma {args.sigma} px, 20 views of the paper's camera; "
          f"Gaussian rates {GAUSSIAN_WITHIN_1_SIGMA:.3f} / {GAUSSIAN_WITHIN_2_SIGMA:.3f}")
    print(f"{'preset':<18} {'pixels':<6} {'within 1':>14} {'within 2':>14} "
          f"{'sigma mean':>10} {'err rms':>8} {'s/trial':>8}")
    for preset in ("fixed-distortion", "all-free"):
        fractions = {"seen": [], "all": []}
        sigmas, errs = [], []
        start = time.perf_counter()
        for seed in range(args.trials):
            views, truth = synthetic_views(sigma=args.sigma, seed=500 + seed)
            sol = calibrate(views, 640, 480, PRESETS["fixed-distortion"])
            if preset == "all-free":
                sol = refine(views, sol.camera, sol.poses, PRESETS["all-free"])
            um = solver_uncertainty(sol)
            errors, ok = board_aligned_errors(sol.camera, sol.poses, ORIFL190, truth,
                                              um.pixels)
            seen = seen_mask(um.pixels, [v.image_points for v in views])
            m2 = mahalanobis_squared(um.covariance[ok], errors[ok])
            for label, mask in (("seen", seen[ok]), ("all", np.ones(ok.sum(), bool))):
                fractions[label].append((np.mean(m2[mask] <= 1), np.mean(m2[mask] <= 4)))
            sigmas.append(np.mean(um.sigma_px()[ok]))
            errs.append(np.sqrt(np.mean(np.sum(errors[ok] ** 2, axis=1))))
        per_trial = (time.perf_counter() - start) / args.trials
        for label, f in fractions.items():
            f = np.array(f)
            mean, se = f.mean(axis=0), f.std(axis=0, ddof=1) / np.sqrt(len(f))
            print(f"{preset:<18} {label:<6} {mean[0]:>7.3f} +-{se[0]:.3f} "
                  f"{mean[1]:>7.3f} +-{se[1]:.3f} {np.mean(sigmas):>10.3f} "
                  f"{np.mean(errs):>8.3f} {per_trial:>8.2f}")


if __name__ == "__main__":
    main()
