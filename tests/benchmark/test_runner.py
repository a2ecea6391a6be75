"""The benchmark's result cache (omnisynth/benchmark/runner.py) cannot lie: an edited,
malformed or stale result file is computed again and the run says so; and the failures a
benchmark run can meet (a dataset of other settings, every calibration failing, a run that
stops) leave no leaderboard that is not this run's.

One small suite (quick.toml's base scenario, the omnisynth calibrator alone: a dataset of 8
views at 320x240 and a 0.1 s calibration) is run once per module; each test works on a copy.
"""

from __future__ import annotations

import json
import os
import shutil

import pytest

from omnisynth.benchmark import BenchmarkProgress, run_benchmark
from omnisynth.benchmark.runner import canonical_sha256
from omnisynth.benchmark.suite import parse_suite
from omnisynth.commands import main
from omnisynth.render.spec import read_toml
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import Calibrator
from tests.conftest import SCENES

QUICK = SCENES / "benchmark" / "quick.toml"
LEADERBOARD = ("leaderboard.md", "leaderboard.json", "projection_difference.png",
               "success.png", "time.png")


def small_table(**changes):
    data = read_toml(QUICK)
    data["calibrators"] = ["omnisynth"]
    data["scenarios"] = [data["scenarios"][0]]
    data.update(changes)
    return data


def small_suite(**changes):
    return parse_suite(small_table(**changes), backends.names())


@pytest.fixture(scope="module")
def first_run(tmp_path_factory, mitsuba_llvm):
    out = tmp_path_factory.mktemp("bench") / "out"
    out.mkdir()
    board = run_benchmark(small_suite(), out)
    return out, board


@pytest.fixture
def run(first_run, tmp_path):
    """A copy of the first run's folder, and its leaderboard row."""
    out = tmp_path / "out"
    shutil.copytree(first_run[0], out)
    return out, first_run[1]["rows"][0]


def result_file(out):
    return out / "results" / "base-seed7" / "omnisynth.json"


def rerun(out):
    said, reused = [], []
    progress = BenchmarkProgress(
        cache_refused=lambda d, c, why: said.append((d, c, why)),
        calibration_done=lambda d, c, entry, again: reused.append(again))
    board = run_benchmark(small_suite(), out, progress=progress)
    return board, said, reused


def test_an_untouched_result_is_reused_silently(run):
    out, row = run
    board, said, reused = rerun(out)
    assert said == [] and reused == [True]
    assert board["rows"][0]["projection_diff_mean_px"] == row["projection_diff_mean_px"]


def test_an_edited_mean_is_computed_again_and_said_never_shown(run):
    out, row = run
    record = json.loads(result_file(out).read_text())
    true_mean = record["entry"]["projection_diff_px"]["mean"]
    assert true_mean > 0.01  # measured 0.23 px: the edit below is visible
    record["entry"]["projection_diff_px"]["mean"] = 0.001
    result_file(out).write_text(json.dumps(record))
    board, said, reused = rerun(out)
    assert said == [("base-seed7", "omnisynth",
                     "edited (its checksum does not match its content)")]
    assert reused == [False]
    assert board["rows"][0]["projection_diff_mean_px"] == true_mean
    assert "0.001" not in (out / "leaderboard.md").read_text()
    fresh = json.loads(result_file(out).read_text())
    assert fresh["entry"]["projection_diff_px"]["mean"] == true_mean


def test_an_edit_with_its_checksum_made_again_is_still_caught_by_the_key(run):
    out, _ = run
    record = json.loads(result_file(out).read_text())
    record["inputs"]["manifest_sha256"] = "0" * 64  # made from another dataset
    body = {k: v for k, v in record.items() if k != "checksum"}
    record["checksum"] = canonical_sha256(body)
    result_file(out).write_text(json.dumps(record))
    _, said, reused = rerun(out)
    assert [why for *_, why in said] == [
        "stale (made from another dataset, code or calibrator settings)"]
    assert reused == [False]


@pytest.mark.parametrize(("content", "why"), [
    (b'{"key": ', "malformed (not JSON (line 1, column 9: Expecting value))"),
    (b'{"key": "x", "entry": 5}', "malformed (not a result file with a checksum)"),
    (b"[" * 100 + b"]" * 100, "malformed (nested more than 64 deep)"),
    (b'{"a": "\x00"}', "malformed (holds a NUL byte (at byte 7))"),
    (b" " * (9 << 20), "malformed (9437184 bytes, more than 8 MiB)"),
])
def test_a_malformed_result_is_computed_again_and_said(run, content, why):
    out, row = run
    result_file(out).write_bytes(content)
    board, said, reused = rerun(out)
    assert said == [("base-seed7", "omnisynth", why)] and reused == [False]
    assert board["rows"][0]["projection_diff_mean_px"] == row["projection_diff_mean_px"]


def test_a_result_that_is_a_fifo_is_refused_without_blocking_and_replaced(run):
    out, _ = run
    result_file(out).unlink()
    os.mkfifo(result_file(out))
    _, said, reused = rerun(out)
    assert said == [("base-seed7", "omnisynth", "malformed (not a regular file)")]
    assert reused == [False] and result_file(out).is_file()


def test_the_command_says_so_in_one_line(run, tmp_path, capsys):
    out, _ = run
    result_file(out).write_text('{"key": ')
    suite_file = tmp_path / "small.toml"  # small_table() as a file
    text = QUICK.read_text().replace('detector = "classic"',
                                     'detector = "classic"\ncalibrators = ["omnisynth"]')
    suite_file.write_text(text[:text.index('[[scenarios]]\nname = "lens-fisheye220"')])
    assert read_toml(suite_file) == small_table()
    assert main(["benchmark", str(suite_file), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "computing it again" in ln]
    assert lines == ["results/base-seed7/omnisynth.json: malformed (not JSON (line 1, column "
                     "9: Expecting value)); computing it again"]
    assert "Traceback" not in err


def test_a_failed_run_leaves_no_older_leaderboard_looking_current(run, monkeypatch):
    out, _ = run
    for name in LEADERBOARD:
        assert (out / name).is_file()
    import omnisynth.benchmark as bench

    def broken(folder, board):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bench, "figures", broken)
    with pytest.raises(OSError):
        run_benchmark(small_suite(), out)
    assert [name for name in LEADERBOARD if (out / name).exists()] == []
    assert result_file(out).is_file()  # the results it is made from stay
    monkeypatch.undo()
    run_benchmark(small_suite(), out)  # the next run makes it again
    assert all((out / name).is_file() for name in LEADERBOARD)
    assert not (out / ".leaderboard-staging").exists()


def test_a_run_whose_every_calibration_fails_still_writes_its_leaderboard(run):
    out, _ = run

    def broken(given):
        raise TypeError("broken on purpose")

    backends.calibrators()["test-broken"] = Calibrator("test-broken", "raises", broken)
    try:
        suite = parse_suite(small_table(calibrators=["test-broken"]), backends.names())
        board = run_benchmark(suite, out)
    finally:
        del backends.calibrators()["test-broken"]
    assert board["rows"][0]["success_rate"] == 0.0
    assert (out / "leaderboard.md").is_file() and (out / "projection_difference.png").is_file()
    assert not (out / "honesty.png").exists()  # the earlier run's, not this one's


def test_a_dataset_of_other_settings_names_what_the_user_can_do(run):
    out, _ = run
    table = small_table()
    table["dataset"]["render"]["spp"] = 3  # the suite changed since the dataset was rendered
    board = run_benchmark(parse_suite(table, backends.names()), out)
    reason = board["rows"][0]["failures"][0]
    assert "--overwrite" not in reason
    assert "datasets/base-seed7 holds a dataset or files of other settings" in reason
    assert "delete that folder to render it again, or give another --out" in reason


@pytest.mark.slow
def test_a_ray_address_that_is_not_ray_is_refused_before_out_is_touched(run, capsys):
    import socket

    pytest.importorskip("ray")
    out, _ = run
    before = sorted(p.name for p in out.iterdir())
    with socket.create_server(("127.0.0.1", 0)) as server:  # the kernel accepts, no one talks
        address = f"127.0.0.1:{server.getsockname()[1]}"
        code = main(["benchmark", str(QUICK), "--out", str(out), "--executor", "ray",
                     "--ray-address", address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"omnisynth: error: --ray-address {address}: nothing answered as "
                             "a Ray cluster within 5 s")
    assert sorted(p.name for p in out.iterdir()) == before  # the leaderboard stays


# ---------------------------------------------------------------------------------------------
# realism axes: one axis of two strengths around the same small suite
# ---------------------------------------------------------------------------------------------

JPEG_AXIS = {"detectors": ["classic", "sb"], "axes": {"jpeg": [
    {"strength": "q50", "image": {"jpeg_quality": 50}},
    {"strength": "q10", "image": {"jpeg_quality": 10}}]}}


def realism_suite(realism=None):
    return small_suite(realism=realism or JPEG_AXIS)


@pytest.fixture(scope="module")
def realism_run(first_run, tmp_path_factory):
    """The first run's folder with a JPEG axis (q50, q10) added: the base dataset and its
    result are reused, the axis's two degraded copies detected and calibrated."""
    out = tmp_path_factory.mktemp("realism") / "out"
    shutil.copytree(first_run[0], out)
    reused = []
    board = run_benchmark(realism_suite(), out, progress=BenchmarkProgress(
        calibration_done=lambda d, c, entry, again: reused.append((d, again))))
    return out, board, reused


def test_the_realism_table_has_a_row_per_strength_detector_and_calibrator(realism_run):
    out, board, reused = realism_run
    assert reused[0] == ("base-seed7", True)  # the base dataset's result, made before
    (axis,) = board["realism"]
    assert [s["name"] for s in axis["strengths"]] == ["none", "q50", "q10"]
    assert [s["datasets"] for s in axis["strengths"]] == [
        ["base-seed7"], ["base.jpeg-q50-seed7"], ["base.jpeg-q10-seed7"]]
    assert [(r["strength"], r["detector"]) for r in axis["detectors"]] == [
        (s, d) for s in ("none", "q50", "q10") for d in ("classic", "sb")]
    assert [(r["strength"], r["calibrator"]) for r in axis["calibrators"]] == [
        ("none", "omnisynth"), ("q50", "omnisynth"), ("q10", "omnisynth")]
    for row in axis["detectors"]:
        assert row["views"] == 8 and 0 <= row["found"] <= 8 and row["failures"] == []
    assert all(r["succeeded"] == 1 for r in axis["calibrators"])
    # the scenario rows are those of the suite without axes
    assert [(r["scenario"], r["calibrator"]) for r in board["rows"]] == [("base", "omnisynth")]
    text = (out / "leaderboard.md").read_text()
    assert "## Realism" in text and "### jpeg" in text and "| q10 | classic |" in text
    assert "realism_jpeg.png" in board["plots"]
    assert (out / "realism_jpeg.png").stat().st_size > 0


def test_a_stronger_jpeg_gives_a_larger_corner_error_than_none(realism_run):
    """JPEG at quality 10 (8x8 blocks, ringing at every edge) moves the classic detector's
    corners more than the rendered PNG's noise does (measured: 0.41 px against 0.24 px on
    this dataset); nothing here knows that number: the test compares the two rows."""
    _, board, _ = realism_run
    rows = {(r["strength"], r["detector"]): r for r in board["realism"][0]["detectors"]}
    none, q10 = rows[("none", "classic")], rows[("q10", "classic")]
    assert none["found"] > 0 and q10["found"] > 0
    assert q10["error_mean_px"] > none["error_mean_px"]


def test_the_cache_key_changes_with_the_strength_and_a_rerun_reuses_everything(realism_run,
                                                                               tmp_path):
    out = tmp_path / "out"
    shutil.copytree(realism_run[0], out)
    keys = {}
    for name in ("base-seed7", "base.jpeg-q50-seed7", "base.jpeg-q10-seed7"):
        for what in ("omnisynth", "detectors"):
            record = json.loads((out / "results" / name / f"{what}.json").read_text())
            keys[name, what] = record["key"]
            if name != "base-seed7":
                assert record["inputs"]["image"]["jpeg_quality"] == int(name[11:13])
    assert len(set(keys.values())) == len(keys)  # six records, six keys
    said, reused = [], []
    run_benchmark(realism_suite(), out, progress=BenchmarkProgress(
        cache_refused=lambda d, c, why: said.append((d, c, why)),
        calibration_done=lambda d, c, entry, again: reused.append(again)))
    assert said == [] and reused == [True, True, True]
    # another quality is another key: computed again, the others reused
    changed = {**JPEG_AXIS, "axes": {"jpeg": [
        JPEG_AXIS["axes"]["jpeg"][0], {"strength": "q10", "image": {"jpeg_quality": 11}}]}}
    said, reused = [], []
    run_benchmark(realism_suite(changed), out, progress=BenchmarkProgress(
        cache_refused=lambda d, c, why: said.append((d, c, why)),
        calibration_done=lambda d, c, entry, again: reused.append(again)))
    assert reused == [True, True, False]
    assert [(d, c) for d, c, _ in said] == [("base.jpeg-q10-seed7", "detectors"),
                                            ("base.jpeg-q10-seed7", "omnisynth")]
    assert all(why.startswith("stale") for _, _, why in said)


def test_a_spec_override_strength_renders_a_dataset_of_its_own(realism_run, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(realism_run[0], out)
    axis = {"detectors": ["classic"], "axes": {"noise": [
        {"strength": "fw250", "response": {"noise": {"full_well": 250.0}}}]}}
    board = run_benchmark(realism_suite(axis), out)
    folder = out / "datasets" / "base.noise-fw250-seed7"
    data = json.loads((folder / "dataset.json").read_text())
    base = json.loads((out / "datasets" / "base-seed7" / "dataset.json").read_text())
    assert data["spec"]["response"]["noise"]["full_well"] == 250.0
    assert data["spec"]["response"]["noise"]["read_noise"] == 3.0  # merged, not replaced
    assert data["run_key"] != base["run_key"]
    rows = board["realism"][0]["detectors"]
    assert [(r["strength"], r["views"]) for r in rows] == [("none", 8), ("fw250", 8)]


def test_transform_image_blurs_by_the_gaussian_and_jpeg_degrades_with_quality(tmp_path):
    """A vertical step edge blurred with sigma 2 px is 255 Phi(x / 2) within one 8-bit level
    (rounding, and the kernel cut at 4 sigma: 6e-5 of its weight); JPEG's error grows as the
    quality falls; the shape is kept."""
    import cv2
    import numpy as np
    from scipy.stats import norm

    from omnisynth.benchmark.runner import transform_image
    from omnisynth.benchmark.suite import ImageTransform

    image = np.zeros((40, 64), np.uint8)
    image[:, 32:] = 255
    png = cv2.imencode(".png", image)[1].tobytes()
    out = cv2.imdecode(np.frombuffer(transform_image(png, ImageTransform(2.0), "x.png"),
                                     np.uint8), cv2.IMREAD_UNCHANGED)
    x = np.arange(64) - 31.5  # the edge lies between columns 31 and 32
    assert out.shape == image.shape
    assert np.abs(out[20].astype(float) - 255 * norm.cdf(x / 2.0)).max() <= 1.0
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (64, 64, 3)).astype(np.uint8), (5, 5), 1)
    png = cv2.imencode(".png", texture)[1].tobytes()
    errors = []
    for quality in (95, 50, 10):
        back = cv2.imdecode(np.frombuffer(transform_image(
            png, ImageTransform(0.0, quality), "x.png"), np.uint8), cv2.IMREAD_UNCHANGED)
        assert back.shape == texture.shape and back.dtype == np.uint8
        errors.append(np.abs(back.astype(float) - texture).mean())
    assert 0 < errors[0] < errors[1] < errors[2]
    deep = cv2.imencode(".png", np.zeros((4, 4), np.uint16))[1].tobytes()
    with pytest.raises(ValueError, match=r"^frames/a\.png: realism image transforms take "
                                         r"8-bit PNGs, got uint16$"):
        transform_image(deep, ImageTransform(1.0), "frames/a.png")


def test_the_detector_statistics_are_observes_with_a_radial_bias(realism_run):
    """found, error mean and max are validate's observe's summary exactly (the same
    detect_view per view); the radial bias is a mean of projections of the offsets, so its
    size is at most the largest offset."""
    from omnisynth.benchmark.runner import detector_statistics
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.detection.observe import observe

    dataset = load_dataset(realism_run[0] / "datasets" / "base-seed7")
    entry = detector_statistics(dataset, ("classic", "sb"))
    _, stats = observe(dataset, "truth", detectors=("classic", "sb"))
    assert entry["status"] == "ok"
    for name in ("classic", "sb"):
        ours, theirs = entry["detectors"][name], stats[name].summary()
        assert {k: ours[k] for k in theirs} == theirs
        if ours["found"]:
            assert ours["corners"] > 0
            assert abs(ours["radial_bias_px"]) <= ours["error_max_px"]
