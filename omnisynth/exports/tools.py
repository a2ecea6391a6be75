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

A rig's camchain (:func:`rig_camchain`): ``cam0`` ... ``camN`` in the rig's order, each with
``cam_overlaps`` and ``rostopic`` ``/camK/image_raw``, and from cam1 on ``T_cn_cnm1``: X_cn =
T_cn_cnm1 X_cnm1 (ConfigReader.py @ea2791f ``setExtrinsicsLastCamToHere``; CameraCalibrator.py
@7acedda chains camN's pose as ``baselines[N-1] * T_camN-1`` and plots camN at
``T_cam0_camN-1 * baseline.inverse()``, and saveChainParametersYaml writes cam_overlaps).

basalt (``basalt``): ``aprilgrid.json`` (``tagCols``, ``tagRows``, ``tagSize``,
``tagSpacing``, the keys of basalt's ``data/aprilgrid_6x6.json``; basalt has only AprilGrid
targets) and ``calibration-truth.json``, the true camera in basalt's calibration.json
(validate/models/camera_files/basalt.py) as double sphere. A rig's: every camera (as it
is where basalt has its model, else fitted as double sphere) with ``T_imu_cam`` = T_rig_cam:
the rig's frame stands for basalt's IMU (body) frame, in which basalt poses its cameras.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from omnisynth.exports import imu as imu_files
from omnisynth.exports.euroc import kalibr_models, rig_folders, rig_poses
from omnisynth.exports.timing import Clock
from omnisynth.render.cameras import CameraModelBase, UnifiedCamera
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import (
    NamedCamera,
    basalt,
    render_camera_file,
    write_camera_file,
)
from omnisynth.validate.models.camera_files.common import dump_yaml, load_yaml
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


def rig_cameras(dataset: Dataset) -> list[NamedCamera]:
    """A rig's cameras as camera-file cameras: ``camK`` in the rig's order, posed in the rig
    (T_rig_cam, the pose the camera-file writers take as T_ref_cam)."""
    return [NamedCamera(folder, m.camera, (m.camera.width, m.camera.height), m.T_rig_cam)
            for folder, m in rig_folders(dataset)]


def cam_overlaps(dataset: Dataset) -> list[list[int]]:
    """Per rig camera, the other cameras (indices) that see a corner of the same target at
    the same rig pose in some pose: the truth of Kalibr's ``cam_overlaps`` (its observation
    graph's edges, MulticamGraph.getCamOverlaps)."""
    names = [m.name for m in dataset.rig or ()]
    seen: list[set[tuple[str, str]]] = [set() for _ in names]
    for pose in rig_poses(dataset):
        for name, (_, frame) in pose.frames.items():
            for target in frame.get("targets") or []:
                if any(bool(v) for v in target.get("corners_valid") or []):
                    seen[names.index(name)].add((pose.frame_id, str(target.get("id"))))
    return [[j for j in range(len(names)) if j != i and seen[i] & seen[j]]
            for i in range(len(names))]


def rig_camchain(dataset: Dataset) -> str:
    """The rig's true camchain (Kalibr's camchain of kalibr_calibrate_cameras): ``camK``
    with its model's entry, ``T_cn_cnm1`` (X_cn = T_cn_cnm1 X_cnm1: T_cn_rig T_rig_cnm1, from
    cam1 on), ``cam_overlaps`` and ``rostopic`` ``/camK/image_raw``; written by the camchain
    writer of validate/models/camera_files/kalibr.py (all digits: it reads back exactly)."""
    cameras = rig_cameras(dataset)
    try:
        text = render_camera_file("kalibr", cameras, reference="cam0")
    except ValidationError as err:
        raise ValidationError(f"DATASET {dataset.root}: {err}") from None
    chain = load_yaml(text)
    overlaps = cam_overlaps(dataset)
    for k, camera in enumerate(cameras):
        chain[camera.name] |= {"cam_overlaps": overlaps[k],
                               "rostopic": f"/{camera.name}/image_raw"}
    return dump_yaml(chain)


def export_kalibr(dataset: Dataset, out: Path, clock: object, named: Path | None = None
                  ) -> dict:
    """Write target.yaml, camchain-truth.yaml and README.txt (``named``: the folder's final
    path, which the README names)."""
    place = named or out
    target = _single_target(dataset, "Kalibr", ("aprilgrid", "checkerboard"))
    if dataset.is_rig:
        return export_kalibr_rig(dataset, out, target, place)
    (out / "target.yaml").write_text(yaml.safe_dump(kalibr_target(target), sort_keys=False))
    chain = kalibr_camchain(dataset)
    (out / "camchain-truth.yaml").write_text(
        yaml.safe_dump(chain, sort_keys=False, default_flow_style=None))
    imu_note = write_imu_files(dataset, out, chain, [np.eye(4)])
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} for Kalibr.

target.yaml           the dataset's target in Kalibr's format
camchain-truth.yaml   the true camera (omni-radtan), to compare with Kalibr's result

Make a bag of the images (omnisynth export --format rosbag, or --format euroc and
kalibr_bagcreater), then:
    kalibr_calibrate_cameras --bag omnisynth.bag --topics /cam0/image_raw \\
        --models omni-radtan --target {place}/target.yaml
and validate Kalibr's result against the truth:
    omnisynth validate {dataset.root} --result camchain-omnisynth.yaml
""" + imu_note)
    return {"frames": len(dataset.raw["frames"])}


def write_imu_files(dataset: Dataset, out: Path, chain: dict, poses: list[np.ndarray]) -> str:
    """With an IMU: Kalibr's imu.yaml and camchain-imucam-truth.yaml (T_cam_imu,
    timeshift_cam_imu), OpenVINS's kalibr_imu_chain.yaml and (pinhole cameras only)
    kalibr_imucam_chain.yaml (omnisynth/exports/imu.py); the README's lines ("" without)."""
    imu = imu_files.dataset_imu(dataset, Clock())
    if imu is None:
        return ""
    if dataset.is_rig:  # each camera's timing record, in the chain's (rig_folders') order
        records = {c["name"]: c.get("timing") for c in dataset.raw["rig"]["cameras"]}
        timings = [records.get(m.name) for _, m in rig_folders(dataset)]
    else:
        timings = [dataset.raw["camera"].get("timing")]
    imucam = imu_files.camchain_imucam(chain, imu, poses, timings)
    (out / "imu.yaml").write_text(imu_files.kalibr_imu_yaml(imu))
    (out / "camchain-imucam-truth.yaml").write_text(imu_files.dump_yaml(imucam))
    (out / "kalibr_imu_chain.yaml").write_text(imu_files.openvins_imu_chain(imu))
    text, why = imu_files.openvins_imucam_chain(imucam)
    if text is not None:
        (out / "kalibr_imucam_chain.yaml").write_text(text)
    zero = [n for n in imu_files.NOISE_NAMES if imu.noise[n] == 0.0]
    return f"""
The IMU ({imu.rate_hz:g} Hz):
imu.yaml                    Kalibr's IMU file (rostopic {imu_files.IMU_TOPIC}, update_rate, noise)
camchain-imucam-truth.yaml  the true cameras with T_cam_imu (X_cam = T_cam_imu X_imu) and
                            timeshift_cam_imu 0.0, to compare with kalibr_calibrate_imu_camera's
kalibr_imu_chain.yaml       OpenVINS's IMU file (an ideal IMU: Tw, Ta, R_IMUto* identity, Tg 0)
""" + ("kalibr_imucam_chain.yaml    OpenVINS's cameras with T_imu_cam (X_imu = T_imu_cam X_cam)\n"
       if text is not None else f"(no kalibr_imucam_chain.yaml for OpenVINS: {why})\n") + (
        f"Kalibr refuses noise values of 0 ({', '.join(zero)}): this IMU is noise free there, "
        "so imu.yaml is for reference\n" if zero else "") + """
    kalibr_calibrate_imu_camera --bag omnisynth.bag --cam camchain-truth.yaml \\
        --imu imu.yaml --target target.yaml
"""


def export_kalibr_rig(dataset: Dataset, out: Path, target: dict, place: Path) -> dict:
    """A rig's target.yaml, camchain-truth.yaml (:func:`rig_camchain`) and README.txt."""
    chain = rig_camchain(dataset)
    (out / "target.yaml").write_text(yaml.safe_dump(kalibr_target(target), sort_keys=False))
    (out / "camchain-truth.yaml").write_text(chain)
    imu_note = write_imu_files(dataset, out, load_yaml(chain),
                               [m.T_rig_cam for _, m in rig_folders(dataset)])
    names = "\n".join(f"    {folder}  <- rig camera {m.name}" for folder, m in rig_folders(dataset))
    topics = " ".join(f"/{folder}/image_raw" for folder, _ in rig_folders(dataset))
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} for Kalibr, a rig of \
{len(dataset.rig or ())} cameras.

target.yaml           the dataset's target in Kalibr's format
camchain-truth.yaml   the true cameras and their relative poses, to compare with Kalibr's
                      result: camK's intrinsics, T_cn_cnm1 (X_cn = T_cn_cnm1 X_cnm1),
                      cam_overlaps (the cameras that see the target with it at some pose)
{names}

Make a bag of the images (omnisynth export --format rosbag, or --format euroc and
kalibr_bagcreater), then:
    kalibr_calibrate_cameras --bag omnisynth.bag --topics {topics} \\
        --models {' '.join(kalibr_models(dataset))} --target {place}/target.yaml
""" + imu_note)
    return {"frames": len(dataset.raw["frames"]), "cameras": len(dataset.rig or ())}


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
    if dataset.is_rig:
        return export_basalt_rig(dataset, out, named or out)
    fitted = convert(dataset.camera, BASALT_MODEL)
    imu = imu_files.dataset_imu(dataset, Clock())
    if imu is None:
        write_camera_file(out / "calibration-truth.json", "basalt", fitted.camera)
    else:  # the IMU's frame is basalt's: T_imu_cam of the camera, the IMU's rate and noise
        camera = fitted.camera
        write_camera_file(out / "calibration-truth.json", "basalt",
                          [NamedCamera("cam0", camera, (camera.width, camera.height),
                                       imu_files.T_imu_cam(imu, np.eye(4)))],
                          reference="imu", extras={"basalt": imu_files.basalt_fields(imu)})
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


def basalt_camera(camera: CameraModelBase) -> tuple[CameraModelBase, str]:
    """A rig camera as basalt holds it: itself where basalt has its model (ucm, eucm, ds,
    kb4: the same parameters), else fitted as double sphere (validate.models.conversion);
    with a line saying which."""
    if not isinstance(camera, UnifiedCamera) and basalt.holds(camera) is None:
        return camera, f"{camera.MODEL}, as it is"
    fitted = convert(camera, BASALT_MODEL)
    return fitted.camera, (f"{camera.MODEL} as {BASALT_MODEL} ({fitted.method}: mean "
                           f"{fitted.mean_px:.4f} px, max {fitted.max_px:.4f} px)")


def export_basalt_rig(dataset: Dataset, out: Path, place: Path) -> dict:
    """A rig's calibration-truth.json: every camera (basalt's model of it) with
    ``T_imu_cam`` = T_rig_cam: the rig's frame stands for basalt's IMU (body) frame, which
    basalt's calibration poses every camera in; and the README."""
    cameras, lines = [], []
    imu = imu_files.dataset_imu(dataset, Clock())
    for named, (_, member) in zip(rig_cameras(dataset), rig_folders(dataset), strict=True):
        camera, how = basalt_camera(named.camera)
        pose = named.pose if imu is None else imu_files.T_imu_cam(imu, named.pose)
        cameras.append(NamedCamera(named.name, camera, named.stated_size, pose))
        lines.append(f"    {named.name}  <- rig camera {member.name}: {how}")
    write_camera_file(out / "calibration-truth.json", "basalt", cameras, reference="imu",
                      extras=None if imu is None else {"basalt": imu_files.basalt_fields(imu)})
    types = " ".join(c.camera.MODEL for c in cameras)
    listed = "\n".join(lines)
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} for basalt, a rig of \
{len(cameras)} cameras.

aprilgrid.json            the dataset's AprilGrid in basalt's format
calibration-truth.json    the true cameras in basalt's models, each with T_imu_cam =
                          T_rig_cam: the rig's frame stands for basalt's IMU (body) frame
{listed}

Export the images as a EuRoC folder (omnisynth export --format euroc --out EUROC), then:
    basalt_calibrate --dataset-path EUROC --dataset-type euroc \\
        --aprilgrid {place}/aprilgrid.json --result-path basalt_result --cam-types {types}
(basalt's EuRoC reader reads mav0/cam0 and mav0/cam1 only.)
""")
    return {"frames": len(dataset.raw["frames"]), "cameras": len(cameras)}
