"""omnisynth's helper inside mrcal's own Python: calibrate with ``mrcal-calibrate-cameras``, lift
pixels and project points with the model it wrote, and predict the projection uncertainty.

This file is a data file of the omnisynth package, run as ``/usr/bin/python3 -I mrcal_tool.py
COMMAND WORKDIR`` by :mod:`omnisynth.validate.models.mrcal_bridge`; it imports only the standard
library, numpy and Debian's ``mrcal`` (python3-mrcal), never omnisynth. The request is
``WORKDIR/request.json`` (scalars) and ``WORKDIR/request.npz`` (arrays); the reply goes to
``WORKDIR/reply.json`` and ``WORKDIR/reply.npz``.

Checked against mrcal 2.2 as Debian ships it (package mrcal 2.2-4+b1):

* ``/usr/bin/mrcal-calibrate-cameras`` (parse_args: --corners-cache, --lensmodel, --focal,
  --object-spacing, --object-width-n, --object-height-n, --imagersize, --outdir; the model is
  written to OUTDIR/camera-0.cameramodel with its optimization_inputs; solve_initial's
  expand_intrinsics draws the new distortion terms from numpy's unseeded generator, which we
  seed, so that a calibration is reproducible);
* ``mrcal/calibration.py: compute_chessboard_corners`` (corners.vnl: legend ``# filename x y
  level``, exactly W*H rows per image in the board's row-major order, ``-`` to skip a point;
  a row with x < 0 or y < 0 is skipped; an image with 3 or fewer valid points is dropped;
  the filenames need not exist with --imagersize, and are matched against the image glob);
* ``mrcal/calibration.py: seed_stereographic`` (pixel (0, 0) is the centre of the top-left
  pixel: the centred pinhole has c = (imagersize - 1) / 2, OpenCV's convention, ours);
* ``mrcal/utils.py: residuals_chessboard`` (residuals of the non-outlier points),
  ``mrcal/model_analysis.py: projection_uncertainty`` (what='covariance': (..., 2, 2)
  pixels^2 of the projection of a fixed ray, atinfinity=True, the observed-pixel noise taken
  from the solve's residuals), ``mrcal.unproject`` / ``mrcal.project`` (the lens model's
  exact maps), ``mrcal.cameramodel`` (optimization_inputs: frames_rt_toref is rt_cam_board for
  a single camera at the reference, ``imagepaths`` names each frame's image).

Commands:

``calibrate``  request: lensmodel, focal, spacing, width_n, height_n, width, height, names
               (one per observation), arrays ``grid`` (Nobs, H, W, 2) pixels, NaN where a
               point is missing, ``uncertainty_pixels`` (M, 2). Reply: ``cameramodel`` (the
               file's text), lensmodel, intrinsics, rms_px, outliers, points, frames (name ->
               rt_cam_board), log tail; arrays ``covariance`` (M, 2, 2).
``lift``       request: cameramodel; array ``pixels`` (N, 2). Reply arrays ``rays`` (N, 3)
               unit, ``valid`` (N,): finite and projecting back within ROUND_TRIP_PX.
``project``    request: cameramodel; array ``points`` (N, 3). Reply arrays ``pixels``,
               ``valid`` (finite).
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

ROUND_TRIP_PX = 0.01
"""A lifted pixel is valid where projecting its ray returns within this many pixels (mrcal's
unproject solves by Newton and returns garbage, not NaN, where it does not converge)."""
LOG_TAIL_LINES = 8
RANDOM_SEED = 0
"""numpy's seed inside mrcal-calibrate-cameras (see calibrate)."""
RETRY_SEEDS = (1, 2, 3)
"""Seeds tried, in order, when a solve ends in mrcal's "Cannot compute the uncertainty:
factorization computation failed" (its final Hessian not positive definite). The initial
distortions it draws (uniform in +-1e-6) decide it: on BoofCV's 26 photographs with the
classic detector's corners, seeds 0 and 1 end there and seed 2 solves."""
FACTORISATION_FAILED = "factorization computation failed"


def _write_vnl(path: str, names: list, grid: np.ndarray) -> None:
    lines = ["# filename x y level"]
    for name, table in zip(names, grid, strict=True):
        rows = table.reshape(-1, 2)
        for x, y in rows.tolist():
            if np.isfinite(x) and np.isfinite(y):
                lines.append(f"{name} {x!r} {y!r} 0")
            else:
                lines.append(f"{name} - - -")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _tool() -> str:
    found = shutil.which("mrcal-calibrate-cameras")
    if found is None and os.path.exists("/usr/bin/mrcal-calibrate-cameras"):
        found = "/usr/bin/mrcal-calibrate-cameras"
    if found is None:
        raise RuntimeError("mrcal-calibrate-cameras not found (apt-get install -y mrcal)")
    return found


def calibrate(req: dict, arrays: dict, workdir: str) -> tuple:
    import mrcal

    names = list(req["names"])
    vnl = os.path.join(workdir, "corners.vnl")
    _write_vnl(vnl, names, arrays["grid"])
    outdir = os.path.join(workdir, "out")
    os.makedirs(outdir, exist_ok=True)
    args = ["--corners-cache", vnl, "--lensmodel", req["lensmodel"],
           "--focal", repr(float(req["focal"])), "--object-spacing", repr(float(req["spacing"])),
           "--object-width-n", str(int(req["width_n"])),
           "--object-height-n", str(int(req["height_n"])),
           "--imagersize", str(int(req["width"])), str(int(req["height"])),
           "--outdir", outdir, req["glob"]]
    # the tool itself, in this interpreter, with numpy's generator seeded: it draws the initial
    # distortions at random (expand_intrinsics: uniform in +-1e-6, unseeded), so two runs on
    # the same corners otherwise end in different solves
    model_path = os.path.join(outdir, "camera-0.cameramodel")
    for seed in (RANDOM_SEED, *RETRY_SEEDS):
        runner = ("import runpy, sys, numpy; numpy.random.seed(RANDOM_SEED); "
                  "sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')"
                  ).replace("RANDOM_SEED", str(seed))
        proc = subprocess.run([sys.executable, "-I", "-c", runner, _tool(), *args],
                              capture_output=True, text=True, cwd=workdir,
                              timeout=float(req.get("timeout_s", 600)))
        log = (proc.stdout + proc.stderr).strip().splitlines()
        last = [line for line in log if line.strip()][-1:] or ["no output"]
        if proc.returncode == 0 or FACTORISATION_FAILED not in last[0]:
            break
    if proc.returncode != 0 or not os.path.exists(model_path):
        raise RuntimeError(f"mrcal-calibrate-cameras exited {proc.returncode}: {last[0]}"
                           + (f" (seeds {RANDOM_SEED} to {seed} tried)" if seed != RANDOM_SEED
                              else ""))
    model = mrcal.cameramodel(model_path)
    oi = model.optimization_inputs()
    residuals = mrcal.residuals_chessboard(oi).reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum(residuals ** 2, axis=1)))) if len(residuals) else None
    paths = [os.path.basename(p) for p in oi.get("imagepaths", [])]
    row_of = {name: k for k, name in enumerate(names)}
    kept = [row_of[p] for p in paths if p in row_of]
    grid = arrays["grid"][kept]
    observed = np.isfinite(grid[..., 0]) & (grid[..., 0] >= 0) & (grid[..., 1] >= 0)
    used = oi["observations_board"][..., 2] > 0
    frames = {name: [float(v) for v in rt]
              for name, rt in zip(paths, oi["frames_rt_toref"], strict=True)}
    inliers = {}  # per image: corners mrcal kept (its outlier rejection can drop a whole view)
    if used.shape[0] == len(paths):
        inliers = {name: int(np.sum(u)) for name, u in zip(paths, used, strict=True)}
    pixels = arrays["uncertainty_pixels"].astype(float)
    covariance = np.full((len(pixels), 2, 2), np.nan)
    if len(pixels):
        rays = mrcal.unproject(pixels, *model.intrinsics(), normalize=True)
        ok = np.all(np.isfinite(rays), axis=1)
        if ok.any():
            covariance[ok] = mrcal.projection_uncertainty(rays[ok], model=model,
                                                          atinfinity=True, what="covariance")
    with open(model_path) as f:
        text = f.read()
    lensmodel, intrinsics = model.intrinsics()
    reply = {"cameramodel": text, "lensmodel": lensmodel,
             "intrinsics": [float(v) for v in intrinsics], "rms_px": rms,
             "outliers": int(np.sum(observed & ~used)) if used.shape == observed.shape else None,
             "points": int(np.sum(observed)), "frames": frames,
             "log": log[-LOG_TAIL_LINES:], "seed": seed, "inliers": inliers}
    return reply, {"covariance": covariance}


def _model(text: str, workdir: str):
    import mrcal

    path = os.path.join(workdir, "model.cameramodel")
    with open(path, "w") as f:
        f.write(text)
    return mrcal.cameramodel(path)


def lift(req: dict, arrays: dict, workdir: str) -> tuple:
    import mrcal

    model = _model(req["cameramodel"], workdir)
    pixels = arrays["pixels"].astype(float).reshape(-1, 2)
    rays = np.full((len(pixels), 3), np.nan)
    valid = np.zeros(len(pixels), dtype=bool)
    if len(pixels):
        rays = mrcal.unproject(pixels, *model.intrinsics(), normalize=True)
        back = mrcal.project(rays, *model.intrinsics())
        err = np.linalg.norm(back - pixels, axis=1)
        valid = np.all(np.isfinite(rays), axis=1) & np.isfinite(err) & (err <= ROUND_TRIP_PX)
    return {}, {"rays": rays, "valid": valid}


def project(req: dict, arrays: dict, workdir: str) -> tuple:
    import mrcal

    model = _model(req["cameramodel"], workdir)
    points = arrays["points"].astype(float).reshape(-1, 3)
    pixels = mrcal.project(points, *model.intrinsics()) if len(points) else np.zeros((0, 2))
    valid = np.all(np.isfinite(pixels), axis=1)
    return {}, {"pixels": pixels, "valid": valid}


COMMANDS = {"calibrate": calibrate, "lift": lift, "project": project}


def main(argv: list) -> int:
    if len(argv) != 3 or argv[1] not in COMMANDS:
        sys.stderr.write(f"usage: mrcal_tool.py {{{','.join(COMMANDS)}}} WORKDIR\n")
        return 2
    workdir = argv[2]
    with open(os.path.join(workdir, "request.json")) as f:
        req = json.load(f)
    with np.load(os.path.join(workdir, "request.npz"), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    scratch = tempfile.mkdtemp(dir=workdir)
    try:
        reply, out = COMMANDS[argv[1]](req, arrays, scratch)
    except Exception as err:  # the caller turns this into a failed calibration
        reply, out = {"error": f"{type(err).__name__}: {str(err).strip()[:400]}"}, {}
    np.savez(os.path.join(workdir, "reply.npz"), **out)
    with open(os.path.join(workdir, "reply.json"), "w") as f:
        json.dump(reply, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
