"""Kalibr's and basalt's own files for a dataset: its target and its true camera.

Kalibr (``kalibr``): ``target.yaml`` and ``camchain-truth.yaml``.

* Target YAML, read by ethz-asl/kalibr
  ``aslam_offline_calibration/kalibr/python/kalibr_common/ConfigReader.py``
  (``CalibrationTargetParameters``): ``target_type: 'aprilgrid'`` with ``tagCols``,
  ``tagRows`` (int >= 3), ``tagSize`` (m, float > 0), ``tagSpacing`` (ratio, float > 0); or
  ``target_type: 'checkerboard'`` with ``targetCols``, ``targetRows`` (inner corners, int >= 3)
  and ``rowSpacingMeters``, ``colSpacingMeters`` (floats). Kalibr has no ChArUco target.
* Camchain: ``cam0`` with ``camera_model: omni``, ``intrinsics [xi, fu, fv, pu, pv]``,
  ``distortion_model: radtan``, ``distortion_coeffs [k1, k2, r1, r2]``, ``resolution [w, h]``,
  ``rostopic``; floats written as floats (Kalibr's reader refuses an int focal length).

basalt (``basalt``): ``aprilgrid.json`` (``tagCols``, ``tagRows``, ``tagSize``,
``tagSpacing``, the keys of basalt's ``data/aprilgrid_6x6.json``; basalt has only AprilGrid
targets) and ``calibration-truth.json``, the true camera in basalt's calibration.json
(validate/models/camera_files/basalt.py) as double sphere.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import write_camera_file
from omnisynth.validate.models.conversion import convert


def _single_target(dataset: Dataset, tool: str, allowed: tuple[str, ...]) -> dict:
    targets = dataset.raw.get("targets") or []
    usable = [t for t in targets if t.get("type", "checkerboard") in allowed]
    if len(usable) != 1:
        kinds = ", ".join(t.get("type", "checkerboard") for t in targets) or "none"
        raise ValidationError(f"DATASET {dataset.root}: {tool} needs exactly one target of type "
                              f"{' or '.join(allowed)}; the dataset has: {kinds}")
    return usable[0]


def kalibr_target(target: dict) -> dict:
    """Kalibr's target YAML fields for a dataset.json target entry."""
    kind = target.get("type", "checkerboard")
    if kind == "aprilgrid":
        return {"target_type": "aprilgrid", "tagCols": int(target["tag_cols"]),
                "tagRows": int(target["tag_rows"]), "tagSize": float(target["tag_size"]),
                "tagSpacing": float(target["tag_spacing"])}
    cols, rows = (int(v) for v in target["inner_corners"])
    return {"target_type": "checkerboard", "targetCols": cols, "targetRows": rows,
            "rowSpacingMeters": float(target["square_size"]),
            "colSpacingMeters": float(target["square_size"])}


def kalibr_camchain(dataset: Dataset) -> dict:
    """The true camera as a one-camera Kalibr camchain."""
    record = dataset.raw["camera"].get("kalibr")
    if record is None:
        raise ValidationError(f"DATASET {dataset.root}: its camera has skew, which Kalibr's "
                              "omni model cannot hold")
    cam = {**record, "intrinsics": [float(v) for v in record["intrinsics"]],
           "distortion_coeffs": [float(v) for v in record["distortion_coeffs"]],
           "resolution": [int(v) for v in record["resolution"]], "rostopic": "/cam0/image_raw"}
    return {"cam0": cam}


def export_kalibr(dataset: Dataset, out: Path, clock: object, named: Path | None = None
                  ) -> dict:
    """Write target.yaml, camchain-truth.yaml and README.txt (``named``: the folder's final
    path, which the README names)."""
    place = named or out
    target = _single_target(dataset, "Kalibr", ("aprilgrid", "checkerboard"))
    (out / "target.yaml").write_text(yaml.safe_dump(kalibr_target(target), sort_keys=False))
    (out / "camchain-truth.yaml").write_text(
        yaml.safe_dump(kalibr_camchain(dataset), sort_keys=False, default_flow_style=None))
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} for Kalibr.

target.yaml           the dataset's target in Kalibr's format
camchain-truth.yaml   the true camera (omni-radtan), to compare with Kalibr's result

Make a bag of the images (omnisynth export --format rosbag, or --format euroc and
kalibr_bagcreater), then:
    kalibr_calibrate_cameras --bag omnisynth.bag --topics /cam0/image_raw \\
        --models omni-radtan --target {place}/target.yaml
and validate Kalibr's result against the truth:
    omnisynth validate {dataset.root} --result camchain-omnisynth.yaml
""")
    return {"frames": len(dataset.raw["frames"])}


BASALT_MODEL = "ds"
"""The model the true camera is given in basalt's calibration.json: double sphere, basalt's
model for wide lenses (the unified model with distortion has no basalt form; it is fitted)."""


def export_basalt(dataset: Dataset, out: Path, clock: object, named: Path | None = None
                  ) -> dict:
    """Write aprilgrid.json, calibration-truth.json (the true camera as double sphere, fitted
    over the image by validate.models.conversion) and README.txt."""

    target = _single_target(dataset, "basalt", ("aprilgrid",))
    grid = kalibr_target(target)
    (out / "aprilgrid.json").write_text(json.dumps(
        {k: grid[k] for k in ("tagCols", "tagRows", "tagSize", "tagSpacing")}, indent=2) + "\n")
    fitted = convert(dataset.camera, BASALT_MODEL)
    write_camera_file(out / "calibration-truth.json", "basalt", fitted.camera)
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} for basalt.

aprilgrid.json            the dataset's AprilGrid in basalt's format
calibration-truth.json    the true camera as basalt's double sphere ({fitted.method}: mean
                          {fitted.mean_px:.4f} px, max {fitted.max_px:.4f} px from the truth
                          over the image); compare basalt's result with the truth itself:

Export the images as a EuRoC folder (omnisynth export --format euroc --out EUROC), then:
    basalt_calibrate --dataset-path EUROC --dataset-type euroc \\
        --aprilgrid {named or out}/aprilgrid.json --result-path basalt_result --cam-types ds
and validate basalt's result against the truth:
    omnisynth validate {dataset.root} --result basalt_result/calibration.json
""")
    return {"frames": len(dataset.raw["frames"])}
