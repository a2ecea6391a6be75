"""The tests mirror the package (docs/DESIGN.md, "Tests"): ``tests/<folder>/test_<module>.py``
tests ``<folder>/<module>.py`` of the package, where ``<folder>`` is the package's folder
(``render/...``, ``validate/...``, or ``omnisynth/<sub-package>`` written without the
``omnisynth/``: ``tests/commands/`` for ``omnisynth/commands/``); a test of several modules
lives beside the highest one it drives (a command's bad-input table in ``tests/commands/``);
``tests/`` itself holds only what concerns the whole package (the layering, the layout, the
README) and the shared fixtures."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
WHOLE_PACKAGE = {"test_layering.py", "test_layout.py", "test_readme.py"}


def package_folder(test_folder: Path) -> Path:
    """The package folder a test folder mirrors."""
    rel = test_folder.relative_to(TESTS)
    top = rel.parts[0]
    return ROOT / rel if top in ("render", "validate") else ROOT / "omnisynth" / rel


def test_every_test_folder_mirrors_a_package_folder():
    wrong = []
    for test in sorted(TESTS.rglob("test_*.py")):
        if test.parent == TESTS:
            if test.name not in WHOLE_PACKAGE:
                wrong.append(f"{test.relative_to(ROOT)}: tests/ holds only whole-package "
                             "tests; move it beside the module it tests")
            continue
        folder = package_folder(test.parent)
        if not (folder / "__init__.py").exists():
            wrong.append(f"{test.relative_to(ROOT)}: {folder.relative_to(ROOT)}/ is no "
                         "package folder")
        if not (test.parent / "__init__.py").exists():
            wrong.append(f"{test.parent.relative_to(ROOT)}/__init__.py is missing (test "
                         "modules of the same name in two folders need it)")
    assert not wrong, "\n".join(wrong)


ACROSS_MODULES = {
    "commands/test_bad_inputs.py": "every subcommand's bad input, one table",
    "commands/test_cli.py": "the command line's errors and exits, across subcommands",
    "commands/test_input_errors_results.py": "input errors before long work, across commands",
    "render/targets/test_fiducial.py": "AprilGrid and ChArUco targets rendered and detected",
    "render/test_dataset_safety.py": "the writer's guarantees: dataset, dataset_folder, faults",
    "validate/dataset/test_verify_rolling_lens.py": "a rolling shutter with a lens: the EXR "
    "against the truth corners, and verify, on one written dataset",
    "validate/models/test_camera_files_stereo_mrcal.py": "OpenCV stereo pairs and mrcal's "
    "splined model through camera_files, compare and the camera command",
}
"""Test files named after no single module, and why."""


def test_every_test_file_is_named_after_its_module_or_says_why():
    """``test_<module>.py`` beside ``<folder>/<module>.py`` (or ``test_<folder>.py`` for the
    folder's package as a whole); the others are listed in ACROSS_MODULES with a reason."""
    unnamed = []
    for test in sorted(TESTS.rglob("test_*.py")):
        if test.parent == TESTS:
            continue
        folder, stem = package_folder(test.parent), test.stem.removeprefix("test_")
        if not ((folder / f"{stem}.py").exists() or (folder / stem).is_dir()
                or folder.name == stem):
            unnamed.append(str(test.relative_to(TESTS)))
    assert sorted(unnamed) == sorted(ACROSS_MODULES), (
        f"named after no module: {sorted(set(unnamed) - set(ACROSS_MODULES))}; listed but "
        f"no longer there: {sorted(set(ACROSS_MODULES) - set(unnamed))}")
