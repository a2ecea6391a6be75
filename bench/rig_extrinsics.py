"""A rig's extrinsics recovered by ``omnisynth validate`` against the truth, over seeds (issue 22).

For each seed the rig spec (default scenes/t265_stereo.toml) is rendered with that seed (its
random views and its sensor noise change with it), then validated as ``omnisynth validate``
does (validate/rig_validation.py: each camera calibrated by ``--calibrator`` from its detected
corners, then the rig solver, intrinsics free), once more from the truth corners (``--noise
0``) for the first seed. Per seed it prints each camera pair's rotation and translation
errors beside the solver's predicted standard deviations, and at the end the RMS of the
errors over the seeds against the RMS of the predictions: if the covariance is honest the
two agree (their ratio near 1; with 10 seeds the ratio of an RMS to its expectation has a
spread of about 1/sqrt(2 x 10 x 3) ~ 13 %). Detected corners are biased, so a ratio well
above 1 measures the detector's bias, which the covariance (noise only) does not know.

Run: ``.venv/bin/python bench/rig_extrinsics.py [--seeds N] [--resolution WxH] [--spp N]
[--frames N]``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "scenes" / "t265_stereo.toml")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--spp", type=int, default=8)
    parser.add_argument("--frames", type=int, default=None, help="rig poses (default: all)")
    parser.add_argument("--resolution", default=None, metavar="WxH")
    parser.add_argument("--calibrator", default="omnisynth")
    args = parser.parse_args()

    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.overrides import Overrides, apply_overrides
    from omnisynth.render.spec import load_spec
    from omnisynth.validate.rig_validation import validate_rig
    from omnisynth.validate.validation import ValidationSettings

    size = tuple(int(v) for v in args.resolution.split("x")) if args.resolution else None
    base = load_spec(args.spec)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.seeds):
            seed = base.seed + k
            spec = apply_overrides(base, Overrides(spp=args.spp, resolution=size, seed=seed))
            data = Path(tmp) / f"seed{seed}"
            write_dataset(spec, data, frame_limit=args.frames)
            runs = [("detected", None)] + ([("truth", 0.0)] if k == 0 else [])
            for source, noise in runs:
                out = Path(tmp) / f"report_{seed}_{source}"
                out.mkdir()
                report = validate_rig(data, out, ValidationSettings(
                    calibrators=[args.calibrator], noise=noise))
                rig = report["rig"]
                if rig["status"] not in ("ok", "not converged"):
                    print(f"seed {seed} {source}: {rig['status']}: {rig.get('reason')}")
                    continue
                for pair in rig["pairs"]:
                    rows.append((seed, source, pair, rig["residual_sigma_px"]))
                    print(f"seed {seed} {source:8s} {pair['pair']}: rotation "
                          f"{pair['rotation_error_deg']:.5f} deg (std "
                          f"{pair['predicted_rotation_std_deg']:.5f}), translation "
                          f"{pair['translation_error_mm']:.4f} mm (std "
                          f"{pair['predicted_translation_std_mm']:.4f}), sigma "
                          f"{rig['residual_sigma_px']:.3f} px", flush=True)
    print()
    print("| source | pair | seeds | RMS rotation error deg | RMS predicted std deg | ratio "
          "| RMS translation error mm | RMS predicted std mm | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for source in ("truth", "detected"):
        for name in sorted({r[2]["pair"] for r in rows if r[1] == source}):
            chosen = [r[2] for r in rows if r[1] == source and r[2]["pair"] == name]

            def rms(key: str, chosen: list = chosen) -> float:
                return math.sqrt(sum(c[key] ** 2 for c in chosen) / len(chosen))

            rot, rot_std = rms("rotation_error_deg"), rms("predicted_rotation_std_deg")
            tr, tr_std = rms("translation_error_mm"), rms("predicted_translation_std_mm")
            print(f"| {source} | {name} | {len(chosen)} | {rot:.3g} | {rot_std:.3g} | "
                  f"{rot / rot_std if rot_std else math.inf:.2f} | {tr:.3g} | {tr_std:.3g} | "
                  f"{tr / tr_std if tr_std else math.inf:.2f} |")


if __name__ == "__main__":
    main()
