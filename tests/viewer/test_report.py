"""Reading a validate report folder for the viewer: what is drawn, what is refused."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from omnisynth.core.reporting import write_json
from omnisynth.render.cameras import ORIFL190
from omnisynth.validate.dataset.load import Dataset, TargetView
from omnisynth.validate.errors import ValidationError
from omnisynth.viewer.report import read_report, reprojected
from tests.synthetic import synthetic_views


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Three exact synthetic views of the calibration board, as a loaded dataset."""
    views, poses = synthetic_views(3)
    root = tmp_path_factory.mktemp("ds")
    tvs = [TargetView(frame_id=v.id, target_id="board", image=root / f"{v.id}.png",
                      inner_corners=(8, 6), object_points=v.object_points,
                      corners_px=v.image_points, corners_valid=np.ones(len(v.image_points), bool),
                      T_cam_target=poses[v.id]) for v in views]
    return Dataset(root=root, name="synthetic", camera=ORIFL190, views=tvs, raw={})


def write_report(folder: Path, dataset, calibrations: dict, name: str = "synthetic") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    per_view = {tv.view_id: {"found": True, "error_mean_px": 0.1, "error_max_px": 0.3}
                for tv in dataset.views}
    write_json(folder / "report.json", {
        "dataset": {"name": name, "path": str(dataset.root), "views": len(dataset.views)},
        "observations": {"source": "classic", "views": len(dataset.views)},
        "detection": {"classic": {"found": 3, "views": 3, "per_view": per_view}},
        "calibrations": calibrations, "results": {}})
    return folder


def unified_file(folder: Path, name: str, camera) -> dict:
    write_json(folder / f"calibration_{name}.json",
               {"calibrator": name, "camera": camera.to_dict(),
                "opencv": {**camera.to_opencv(), "width": camera.width,
                           "height": camera.height}})
    return {"status": "ok", "model": "omnidir", "xi": camera.xi, "rms_px": 0.1,
            "projection_diff_px": {"mean": 0.2}, "file": f"calibration_{name}.json"}


def test_a_calibration_is_drawn_and_a_failed_one_is_listed_with_its_reason(tmp_path, dataset):
    folder = tmp_path / "report"
    folder.mkdir()
    off = dataclasses.replace(ORIFL190, u0=ORIFL190.u0 + 2.0)
    report = read_report(write_report(folder, dataset, {
        "exact": unified_file(folder, "exact", ORIFL190),
        "shifted": unified_file(folder, "shifted", off),
        "broken": {"status": "failed", "reason": "did not converge"}}), dataset)
    by = {c.name: c for c in report.calibrations}
    assert by["broken"].camera is None and "did not converge" in by["broken"].note
    assert report.source == "classic" and set(report.detection["classic"]) == {
        tv.view_id for tv in dataset.views}
    for tv in dataset.views:
        exact = reprojected(by["exact"].camera, tv.T_cam_target, tv.object_points)
        np.testing.assert_allclose(exact, tv.corners_px, atol=1e-9)  # the truth itself
        shifted = reprojected(by["shifted"].camera, tv.T_cam_target, tv.object_points)
        np.testing.assert_allclose(shifted - tv.corners_px, [[2.0, 0.0]] * len(shifted),
                                   atol=1e-9)


def test_an_unreadable_calibration_file_is_not_drawn_and_says_why(tmp_path, dataset):
    folder = tmp_path / "report"
    folder.mkdir()
    (folder / "calibration_x.json").write_text("{not json")
    report = read_report(write_report(folder, dataset, {
        "x": {"status": "ok", "file": "calibration_x.json"}}), dataset)
    assert report.calibrations[0].camera is None
    assert "calibration_x.json" in report.calibrations[0].note


@pytest.mark.parametrize("case", ["missing", "no-report-json", "not-json", "other-dataset",
                                  "not-a-report"])
def test_a_folder_that_is_not_this_datasets_report_is_refused_naming_the_flag(
        tmp_path, dataset, case):
    folder = tmp_path / "report"
    if case == "no-report-json":
        folder.mkdir()
    elif case == "not-json":
        folder.mkdir()
        (folder / "report.json").write_text("{x")
    elif case == "other-dataset":
        write_report(folder, dataset, {}, name="another")
    elif case == "not-a-report":
        folder.mkdir()
        (folder / "report.json").write_text(json.dumps({"dataset": 3}))
    with pytest.raises(ValidationError, match="^--report ") as err:
        read_report(folder, dataset)
    assert "\n" not in str(err.value)
