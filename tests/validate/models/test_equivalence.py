"""The unified model against other mappings (Section IV-B) and conversions to other models."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.render.cameras import ORIFL190, double_sphere, kannala_brandt
from omnisynth.validate.models.conversion import to_double_sphere, to_kannala_brandt, to_ucm
from omnisynth.validate.models.equivalence import fit_t1, fit_t2


@pytest.mark.parametrize("max_deg", [90.0, 95.0])
def test_stereographic_is_xi_one_exactly(max_deg):
    fit = fit_t2("stereographic", max_deg)
    assert abs(fit.params["xi"] - 1.0) < 1e-9 and abs(fit.params["f"] - 2.0) < 1e-9
    assert fit.summary()["max_residual_px"] < 1e-6


def test_perspective_is_xi_zero():
    fit = fit_t2("perspective", 80.0)
    assert fit.params["xi"] < 1e-9 and abs(fit.params["f"] - 1.0) < 1e-8


def test_fitzgibbons_division_model_is_xi_one():
    """r_p = r_f / (1 + lambda r_f^2) inverts to eq. (7) with xi = 1 (a closed form)."""
    fit = fit_t1("fitzgibbon")
    assert abs(fit.params["xi"] - 1.0) < 1e-8
    assert fit.summary()["max_residual_px"] < 1e-6


def test_equidistant_fit_is_close_but_not_exact():
    fit = fit_t2("equidistant", 95.0)
    s = fit.summary()
    assert 1.0 < fit.params["xi"] < 3.0
    assert 0.01 < s["max_residual_px"] < 20.0  # an approximation, as in the paper's Fig. 6


def test_kannala_brandt_matches_opencv_fisheye():
    params = np.array([300.0, 310.0, 320.0, 240.0, 0.01, -0.02, 0.003, -0.0004])
    pts = np.random.default_rng(0).normal(size=(500, 3))
    pts[:, 2] = np.abs(pts[:, 2]) + 0.05  # cv2.fisheye needs z > 0
    uv, valid = kannala_brandt.project(params, pts)
    k = np.array([[300.0, 0, 320.0], [0, 310.0, 240.0], [0, 0, 1]])
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k,
                                       params[4:])
    assert valid.all() and np.abs(uv - ref.reshape(-1, 2)).max() < 1e-9


def test_conversions_of_the_papers_camera():
    _, ucm_err = to_ucm(ORIFL190)
    assert ucm_err["max_px"] < 1e-9  # closed form
    ds, ds_err = to_double_sphere(ORIFL190)
    assert ds_err["max_px"] < 1e-6 and abs(ds["xi"]) < 1e-6  # ucm is double sphere, xi = 0
    kb, kb_err = to_kannala_brandt(ORIFL190)
    assert kb_err["max_px"] < 0.05 and kb_err["invalid_fraction"] == 0
    rays, valid = ORIFL190.unproject(ORIFL190.pixel_grid(8).reshape(-1, 2))
    uv, ok = double_sphere.project(np.array(list(ds.values())), rays[valid])
    assert ok.all() and np.abs(uv - ORIFL190.pixel_grid(8).reshape(-1, 2)[valid]).max() < 1e-6


@pytest.mark.slow
def test_fit_cli_writes_tables_and_plots(tmp_path):
    assert main(["fit", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "fit.json").read_text())
    names = {r["mapping"] for r in report["captured_rays"]}
    assert {"equidistant", "stereographic", "orthographic", "equisolid", "polynomial"} <= names
    assert {r["mapping"] for r in report["pinhole_based"]} == {
        "polynomial", "division", "division-1", "fitzgibbon", "rational", "logarithmic"}
    assert report["conversions"]["kb"]["status"] == "ok"
    for name in ("fit.md", "fig5_pinhole_based.png", "fig6_captured_rays.png"):
        assert (tmp_path / name).is_file()
