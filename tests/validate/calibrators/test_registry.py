"""The calibrator registry (validate/calibrators/registry.py): back ends found by themselves,
run in the order their starts need, failures as results."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from omnisynth.validate.calibrators import registry
from omnisynth.validate.calibrators.base import CalibrationInput, Calibrator
from omnisynth.validate.records import CalibrationResult

PACKAGE_DIR = Path(registry.__file__).parent
DROPPED = '''"""A calibrator dropped in by tests/validate/calibrators/test_registry.py."""
from omnisynth.validate.calibrators.base import Calibrator
from omnisynth.validate.records import CalibrationResult


def _fail(given):
    return CalibrationResult(name="test-dropped-in", status="failed", reason="a test")


CALIBRATORS = (Calibrator("test-dropped-in", "a test's calibrator", _fail),)
'''


def test_a_module_dropped_in_is_a_calibrator_of_every_command():
    """Adding a calibrator is adding one file: a new module in validate/calibrators/ appears
    in validate's --calibrator choices (and in motion's --calibration help) in a fresh
    process, without any list being edited."""
    path = PACKAGE_DIR / f"zz_dropped_in_{os.getpid()}.py"
    path.write_text(DROPPED)
    try:
        for command in (["validate", "--help"], ["motion", "--help"]):
            out = subprocess.run([sys.executable, "-m", "omnisynth", *command],
                                 capture_output=True, text=True, check=True).stdout
            assert "test-dropped-in" in out, (command, out)
        names = subprocess.run(
            [sys.executable, "-c", "from omnisynth.validate import calibrator_names; "
             "print(calibrator_names())"], capture_output=True, text=True, check=True).stdout
        assert "test-dropped-in" in names
    finally:
        path.unlink()
    out = subprocess.run([sys.executable, "-m", "omnisynth", "validate", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "test-dropped-in" not in out


def test_every_back_end_is_found():
    assert set(registry.names()) >= {
        "omnisynth", "omnisynth-free", "opencv-omnidir", "opencv-omnidir-fixed",
        "opencv-fisheye", "mrcal-opencv8", "mrcal-splined", "omnisynth-photometric"}


def test_a_start_runs_first_once_and_chains_are_checked(monkeypatch):
    found = dict(registry.calibrators())
    found["test-a"] = Calibrator("test-a", "", lambda g: None, start=lambda o: "test-b")
    found["test-b"] = Calibrator("test-b", "", lambda g: None, start=lambda o: o.get("b"))
    monkeypatch.setattr(registry, "calibrators", lambda: found)
    assert registry.in_run_order(["test-a", "omnisynth"], {}) == ["test-b", "test-a",
                                                                 "omnisynth"]
    assert registry.in_run_order(["test-b", "test-a"], {}) == ["test-b", "test-a"]
    with pytest.raises(ValueError, match="test-a -> test-b -> test-a"):
        registry.in_run_order(["test-a"], {"b": "test-a"})
    order = registry.in_run_order(["omnisynth-photometric"],
                                  {"photometric_start": "omnisynth-free"})
    assert order == ["omnisynth-free", "omnisynth-photometric"]


def test_unmet_needs_are_failed_results_not_exceptions():
    given = CalibrationInput([], 640, 480)
    result = registry.run("omnisynth-photometric", given)
    assert result.status == "failed" and "needs the dataset's images" in result.reason
    few = registry.run("omnisynth", given)
    assert few.status == "failed" and "at least 3 needed" in few.reason
    with pytest.raises(KeyError, match="--calibrator: unknown 'nope'"):
        registry.run("nope", given)


def test_a_name_declared_twice_is_refused(monkeypatch):
    path = PACKAGE_DIR / f"zz_twice_{os.getpid()}.py"
    path.write_text(DROPPED.replace("test-dropped-in", "omnisynth"))
    try:
        registry.calibrators.cache_clear()
        with pytest.raises(RuntimeError, match="'omnisynth' is declared twice"):
            registry.calibrators()
    finally:
        path.unlink()
        sys.modules.pop(f"{registry.PACKAGE}.{path.stem}", None)
        registry.calibrators.cache_clear()
    assert isinstance(registry.run("omnisynth", CalibrationInput([], 640, 480)),
                      CalibrationResult)
