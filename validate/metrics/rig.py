"""A rig's extrinsics against the truth: the relative pose of every camera pair.

A rig's extrinsics are given as T_cam0_camk (camera k's frame -> the reference camera's, metres,
OpenCV frames; X_cam0 = T_cam0_camk X_camk). The truth is dataset.json's T_rig_cam of each
camera, so T_cam0_camk = T_rig_cam0^-1 T_rig_camk. A tool's rig file states each camera's pose
in its own reference (Kalibr's chain T_cn_cnm1, basalt's T_imu_cam, OpenCV's stereo R, T): the
camera-file readers (validate/models/camera_files) give every camera's T_ref_cam, and
T_cami_camj = T_ref_cami^-1 T_ref_camj is what is compared, whatever the reference.

For a pair (i, j), with T_ij = T_cami_camj estimated and T*_ij true:

    rotation error    = angle(R*_ij R_ij^T)                         degrees
    translation error = |t_ij - t*_ij|                              millimetres
    baseline error    = |t_ij| - |t*_ij|                            millimetres (signed)

t_ij being camj's centre in cami's frame (the baseline vector).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from omnisynth.core.geometry import invert, rotation_error_deg


def truth_extrinsics(rig_poses: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """T_cam0_camk of every camera from their T_rig_cam (the first is cam0), in order."""
    names = list(rig_poses)
    cam0_rig = invert(np.asarray(rig_poses[names[0]], dtype=float))
    return {name: cam0_rig @ np.asarray(pose, dtype=float) for name, pose in rig_poses.items()}


def relative_pose(extrinsics: Mapping[str, np.ndarray], i: str, j: str) -> np.ndarray:
    """T_cami_camj from T_ref_cam of both (any common reference)."""
    return invert(np.asarray(extrinsics[i], dtype=float)) @ np.asarray(extrinsics[j], dtype=float)


def camera_pairs(names: Sequence[str]) -> list[tuple[str, str]]:
    """The pairs a rig's report lists: each camera against the reference (cam0, camk), then
    each camera against the one before it where that is another pair (Kalibr's chain)."""
    pairs = [(names[0], n) for n in names[1:]]
    pairs += [(a, b) for a, b in zip(names[1:], names[2:], strict=False)]
    return pairs


def pair_errors(estimate: Mapping[str, np.ndarray], truth: Mapping[str, np.ndarray],
                pairs: Sequence[tuple[str, str]]) -> list[dict[str, float | str]]:
    """One row per pair: the estimated and true baseline (mm) and the errors of the module
    docstring. ``estimate`` and ``truth`` map camera names to T_ref_cam (each in its own
    reference); every name of ``pairs`` must be in both."""
    rows = []
    for i, j in pairs:
        est, true = relative_pose(estimate, i, j), relative_pose(truth, i, j)
        rows.append({
            "pair": f"{i}-{j}", "first": i, "second": j,
            "rotation_error_deg": rotation_error_deg(true[:3, :3], est[:3, :3]),
            "translation_error_mm": 1000.0 * float(np.linalg.norm(est[:3, 3] - true[:3, 3])),
            "baseline_mm": 1000.0 * float(np.linalg.norm(est[:3, 3])),
            "true_baseline_mm": 1000.0 * float(np.linalg.norm(true[:3, 3])),
            "baseline_error_mm": 1000.0 * float(np.linalg.norm(est[:3, 3])
                                                - np.linalg.norm(true[:3, 3])),
        })
    return rows


def camera_imu_errors(estimate: Mapping[str, np.ndarray], truth: Mapping[str, np.ndarray]
                      ) -> list[dict[str, float | str]]:
    """Each camera's pose in the IMU frame, T_imu_cam, against the truth (dataset.json:
    T_rig_imu^-1 T_rig_cam): rotation error (degrees) and translation error (millimetres) of
    the module docstring, with the IMU as the first frame of the pair."""
    rows = []
    for name, true in truth.items():
        est = np.asarray(estimate[name], dtype=float)
        rows.append({
            "camera": name,
            "rotation_error_deg": rotation_error_deg(true[:3, :3], est[:3, :3]),
            "translation_error_mm": 1000.0 * float(np.linalg.norm(est[:3, 3] - true[:3, 3])),
        })
    return rows
