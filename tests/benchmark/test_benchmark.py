"""omnisynth benchmark (omnisynth/benchmark/): the shipped suites, an end-to-end run of the
quick suite with extra --result rows, reuse on a rerun, failures as rows."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from omnisynth.benchmark import BenchmarkProgress, load_suite, realism_axes, run_benchmark
from omnisynth.benchmark.suite import APERTURE_SPP_FLOOR, parse_suite
from omnisynth.commands import main
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.spec import read_toml
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import Calibrator
from tests.conftest import SCENES

DEFAULT = SCENES / "benchmark" / "default.toml"
QUICK = SCENES / "benchmark" / "quick.toml"


def _horizontal_fov_deg(camera: UnifiedCamera) -> float:
    edges = np.array([[-0.5, camera.v0], [camera.width - 0.5, camera.v0]])
    rays, valid = camera.unproject(edges)
    assert valid.all()
    return float(np.degrees(np.arccos(rays[0] @ rays[1])))


def test_the_default_suite_varies_one_axis_at_a_time_around_the_base_case():
    suite = load_suite(DEFAULT, backends.names())
    assert len(suite.seeds) == 3 and set(suite.calibrators) == set(backends.names())
    base = next(s for s in suite.scenarios if s.name == "base")
    assert (base.lens, base.target, base.views, base.off_axis_deg, base.noise) == (
        "orifl190", "checkerboard", 25, 90.0, True)
    axes = ("lens", "target", "views", "off_axis_deg", "noise")
    for scenario in suite.scenarios:
        changed = [a for a in axes if getattr(scenario, a) != getattr(base, a)]
        assert len(changed) <= 1, f"{scenario.name} changes {changed}"
    assert {s.lens for s in suite.scenarios} == {"orifl190", "moderate", "wide120", "fisheye220"}
    assert {s.target for s in suite.scenarios} == {"checkerboard", "aprilgrid", "charuco"}
    assert {s.views for s in suite.scenarios} == {10, 25, 50}
    assert {s.off_axis_deg for s in suite.scenarios} == {45.0, 90.0}
    assert {s.noise for s in suite.scenarios} == {True, False}
    # the lenses the issue names
    cameras = {name: UnifiedCamera.from_dict(lens["camera"])
               for name, lens in suite.lenses.items()}
    assert cameras["orifl190"].xi == 2.916
    moderate = cameras["moderate"]
    assert abs(moderate.xi - 1.7) < 0.05 and all(moderate.D != 0)
    assert cameras["wide120"].xi == pytest.approx(0.3)
    assert _horizontal_fov_deg(cameras["wide120"]) == pytest.approx(120.0, abs=1.0)
    assert math.degrees(cameras["fisheye220"].max_theta) >= 110.0
    rays, valid = cameras["fisheye220"].unproject(np.array([[320.0, 240.0 - 235.0]]))
    assert valid.all() and math.degrees(math.acos(rays[0, 2])) == pytest.approx(110.0, abs=1.0)
    # every dataset spec of the suite parses, and the target types are the spec's
    spec = suite.spec(next(s for s in suite.scenarios if s.target == "charuco"), 1)
    assert spec.targets[0].board.TYPE == "charuco"
    noise_off = next(s for s in suite.scenarios if not s.noise)
    assert suite.spec(noise_off, 1).response.noise is None
    assert suite.spec(base, 1).response.noise is not None


def test_quick_keeps_one_seed_and_caps_views_and_spp():
    suite = load_suite(DEFAULT, backends.names()).quick_suite()
    assert len(suite.seeds) == 1 and suite.scenarios
    assert all(s.views <= 10 for s in suite.scenarios)
    assert suite.spec(suite.scenarios[0], suite.seeds[0]).render.spp <= 8


def _truth_files(folder, suite):
    """One omnisynth JSON camera file per dataset: the true camera (a --result NAME=DIR)."""
    folder.mkdir()
    for scenario in suite.scenarios:
        for seed in suite.seeds:
            camera = dict(suite.lenses[scenario.lens]["camera"])
            (folder / f"{suite.dataset_name(scenario, seed)}.json").write_text(
                json.dumps({"model": "omnidir", **camera}))


@pytest.mark.slow
def test_the_quick_suite_end_to_end_then_a_rerun_reuses_everything(tmp_path, capsys):
    suite = load_suite(QUICK, backends.names())
    out, truth, empty = tmp_path / "bench", tmp_path / "truth", tmp_path / "empty"
    _truth_files(truth, suite)
    empty.mkdir()
    code = main(["benchmark", str(QUICK), "--out", str(out), "--result", f"truth={truth}",
                 "--result", f"nothing={empty}"])
    assert code == 0
    assert "leaderboard:" in capsys.readouterr().out
    board = json.loads((out / "leaderboard.json").read_text())
    names = [*suite.calibrators, "truth", "nothing"]
    assert board["calibrators"] == names
    assert len(board["rows"]) == len(suite.scenarios) * len(names)
    for plot in board["plots"]:
        assert (out / plot).stat().st_size > 0
    text = (out / "leaderboard.md").read_text()
    for row in board["rows"]:
        assert row["seeds"] == 1
        # every failure is a row with its reason, never a stopped run
        if row["succeeded"] == 0:
            assert row["failures"] and all(f"**{row['calibrator']}** on {row['scenario']}: "
                                           f"{reason}" in text for reason in row["failures"])
        if row["calibrator"] == "truth":  # the true camera judged against itself
            assert row["success_rate"] == 1.0 and row["projection_diff_mean_px"] < 1e-9
        if row["calibrator"] == "nothing":
            assert row["success_rate"] == 0.0 and "no result" in row["failures"][0]
    base = {r["calibrator"]: r for r in board["rows"] if r["scenario"] == "base"}
    assert base["omnisynth"]["success_rate"] == 1.0
    assert base["omnisynth"]["projection_diff_mean_px"] < 1.0  # 8 views, 4 spp: measured 0.24
    for name in suite.calibrators:
        assert (out / "results" / "base-seed7" / f"{name}.json").exists()

    reused, rendered = [], []
    progress = BenchmarkProgress(
        calibration_done=lambda d, c, e, again: reused.append(again),
        frame=lambda d, done, n, status: rendered.append(status == "rendered"))
    again = run_benchmark(suite, out, {"truth": truth}, progress=progress)
    assert reused and all(reused) and not any(rendered)
    first = {(r["scenario"], r["calibrator"]): r for r in board["rows"]}
    for row in again["rows"]:
        assert row["projection_diff_mean_px"] == first[row["scenario"],
                                                      row["calibrator"]]["projection_diff_mean_px"]

    # a calibrator that raises something run() does not catch is a failed row, and the others
    # still run (here: their results reused)
    def broken(given):
        raise TypeError("broken on purpose")

    backends.calibrators()["test-broken"] = Calibrator("test-broken", "raises", broken)
    try:
        data = read_toml(QUICK)
        data["calibrators"] = ["test-broken", "omnisynth"]
        small = parse_suite(data, backends.names())
        board = run_benchmark(small, out)
    finally:
        del backends.calibrators()["test-broken"]
    rows = {(r["scenario"], r["calibrator"]): r for r in board["rows"]}
    assert rows["base", "test-broken"]["success_rate"] == 0.0
    assert "TypeError: broken on purpose" in rows["base", "test-broken"]["failures"][0]
    assert rows["base", "omnisynth"]["success_rate"] == 1.0


def _without_times(value):
    """leaderboard.json as compared: every ``seconds`` and ``wall_seconds`` left out."""
    if isinstance(value, dict):
        return {k: _without_times(v) for k, v in value.items()
                if k not in ("seconds", "wall_seconds")}
    if isinstance(value, list):
        return [_without_times(v) for v in value]
    return value


@pytest.mark.slow
def test_on_ray_the_leaderboard_is_the_local_runs_times_aside(tmp_path, capsys):
    """issue 27, item 4: renders, detection and every calibration as Ray tasks (2 workers of
    a local head) give the local run's leaderboard.json, exactly, but for the times (NaN
    compared as NaN: json.loads gives nan for both, and their text is the same)."""
    pytest.importorskip("ray")
    local, ray = tmp_path / "local", tmp_path / "ray"
    assert main(["benchmark", str(QUICK), "--out", str(local)]) == 0
    assert main(["benchmark", str(QUICK), "--out", str(ray), "--executor", "ray",
                 "--workers", "2"]) == 0
    boards = [json.loads((out / "leaderboard.json").read_text()) for out in (local, ray)]
    assert json.dumps(_without_times(boards[0])) == json.dumps(_without_times(boards[1]))
    assert any(row["succeeded"] for row in boards[0]["rows"])  # not two empty boards
    for name in ("base-seed7", "lens-fisheye220-seed7"):  # the same renders, too
        files = [json.loads((out / "datasets" / name / "dataset.json").read_text())["files"]
                 for out in (local, ray)]
        frames = [{k: v for k, v in f.items() if k.startswith(("images/", "exr/"))}
                  for f in files]
        assert frames[0] and frames[0] == frames[1]


def test_a_defocus_strength_below_the_aperture_floor_says_so_in_the_leaderboard():
    """default.toml's defocus strengths are rendered at its 16 spp: their rows say that the
    path tracer's noise is in them (suite.APERTURE_SPP_FLOOR); realism.toml's are not."""
    default = load_suite(DEFAULT, backends.names())
    (axis,) = [a for a in realism_axes(default) if a["name"] == "defocus"]
    flagged = {s["name"]: "aperture sampled by 16 rays per pixel" in s["what"]
               for s in axis["strengths"]}
    assert flagged == {"none": False, "R10mm": True, "R20mm": True}
    assert [s["spp"] for s in axis["strengths"]] == [16, 16, 16]
    small = load_suite(SCENES / "benchmark" / "realism.toml", backends.names())
    for axis in realism_axes(small):
        for strength in axis["strengths"]:
            assert "aperture sampled by" not in strength["what"]
            if axis["name"] == "defocus" and strength["name"] != "none":
                assert strength["spp"] == APERTURE_SPP_FLOOR
