"""``omnisynth twin CALIBRATION_DIR --out DATASET``: render a real calibration session again
with the recovered camera and poses, calibrate the render the same way, and report the true
error of this setup (in DATASET and in the calibration's own report)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from omnisynth.core.progress import ProgressCallback, progress_bar, say

INTERRUPTED_HINT = "run the same command again to resume the render"


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``twin`` subcommand's arguments."""
    from omnisynth.validate.photos.twin import DEFAULT_SPP

    t = sub.add_parser("twin", help="render a real calibration session again with its "
                                    "recovered camera and poses, and measure its true error")
    t.add_argument("calibration", type=Path, metavar="CALIBRATION_DIR",
                   help="a folder omnisynth calibrate wrote (holds session.json)")
    t.add_argument("--out", required=True, type=Path, metavar="DATASET",
                   help="the twin's folder: render/ (an omnisynth dataset), images/ (matched "
                        "to the photographs), twin.json, report.md")
    t.add_argument("--calibrator", metavar="NAME",
                   help="the calibration rendered (a unified-model one; default: the unified "
                        "calibration with the smallest RMS)")
    t.add_argument("--spp", type=int, default=DEFAULT_SPP, metavar="N",
                   help=f"samples per pixel of the render (default {DEFAULT_SPP})")
    t.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the render and of the matched images' noise")
    t.add_argument("--overwrite", action="store_true",
                   help="replace a twin of another run (other settings or calibration) in --out")


def run(args: argparse.Namespace) -> int:
    """Render, match, calibrate, compare; rewrite the calibration's report with the twin."""
    from omnisynth.core.reporting import prepare_output_folder, write_json
    from omnisynth.exports.staging import staged_folder
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import MAX_SPP, parse_spec
    from omnisynth.render.targets import Checkerboard, target_from_record
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.photos import twin
    from omnisynth.validate.photos.report import write_report
    from omnisynth.validate.photos.session import (
        Progress,
        run_session,
        settings_of,
        write_session,
    )

    if not 1 <= args.spp <= MAX_SPP:
        raise ValidationError(f"--spp: must be an integer 1 to {MAX_SPP}, got {args.spp}")
    if args.seed < 0:
        raise ValidationError(f"--seed: must be an integer >= 0, got {args.seed}")
    record = twin.read_session(args.calibration)
    where = args.calibration / "session.json"
    check_twin_folder(args.out, args.calibration, record)
    check_calibrator(args.calibration, args.calibrator)
    try:
        settings = settings_of(record)
        target = target_from_record(record["target"])
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ValidationError(f"{where}: malformed ({type(err).__name__}: {err})") from None
    twin.check_images(record, where)
    say("running the real session again (its detections and calibrations)")
    try:
        real = run_session(settings, Progress(), target=target)
    except ValidationError as err:
        raise ValidationError(f"{where} (the session's settings): {err}") from None
    name, chosen = twin.chosen_calibration(real, args.calibrator)
    order = [v.id for v in real.views if v.id in chosen.poses]
    board = twin.board_errors(chosen, real.views, target) if isinstance(
        target, Checkerboard) else None  # the real board's print error and bend
    deformation = None if board is None else board.deformation(args.seed)
    spec = parse_spec(twin.twin_spec(chosen.camera, target, chosen.poses, order, args.spp,
                                     args.seed, deformation))
    out = prepare_output_folder(args.out, subfolders=(twin.RENDER_FOLDER, twin.IMAGES_FOLDER))
    started = time.perf_counter()
    with ProgressCallback("rendering the twin", "frame") as progress:
        write_dataset(spec, out / twin.RENDER_FOLDER, progress=progress,
                      overwrite=args.overwrite)
    render_seconds = time.perf_counter() - started
    bar = progress_bar(total=len(order), desc="matching", unit="image")
    try:
        photos, params = twin.match_images(out / twin.RENDER_FOLDER, real, order, args.seed,
                                           progress=lambda _n: bar.update(1))
    finally:
        bar.close()
    hashes = twin.write_images(out / twin.IMAGES_FOLDER, photos)
    say(f"calibrating the twin with {', '.join(real.results)}")
    calibrated = twin.calibrate_twin(photos, real, settings.loss, settings.loss_scale)
    truth_poses = twin.truth_poses(out / twin.RENDER_FOLDER, order, target.id)
    sections, fields = twin.comparison(real, calibrated, chosen.camera, truth_poses)
    twin_board = None if board is None or calibrated.results[name].status != "ok" else \
        twin.board_errors(calibrated.results[name], calibrated.views, target)
    sections["board"] = twin.board_section(board, twin_board, deformation)
    twin_entry: dict[str, Any] = {
        "dataset": str(out.resolve()), "calibrator": name, "views": len(order),
        "detector": real.detector, "render_seconds": render_seconds, "spp": args.spp,
        "seed": args.seed, "matching": params, **sections,
        "notes": _notes(params, sections) + twin.board_notes(sections["board"])}
    write_json(out / twin.TWIN_FILE, {"source": str(args.calibration.resolve()),
                                      "camera": chosen.camera.to_dict(), "images": hashes,
                                      **twin_entry})
    with staged_folder(args.calibration, overwrite=True) as stage:
        report = write_session(stage, real, settings)
        report["twin"] = twin_entry
        write_report(stage, real, report, twin_errors=fields)
    (out / "report.md").write_text(_twin_markdown(twin_entry))
    for calibrator, c in twin_entry["comparison"].items():
        true = c["true_error_covered_mean_px"]
        print(f"{calibrator}: real rms {c['real_rms_px']:.3f} px, twin rms "
              f"{c['twin_rms_px']:.3f} px; twin true error "
              f"{'-' if true is None else format(true, '.3f')} px (covered pixels)")
    print(f"twin: {out}; report: {args.calibration / 'report.md'} (the twin's section added)")
    return 0


def check_twin_folder(out: Path, calibration: Path, record: dict[str, Any]) -> None:
    """Refuse a twin folder that is, holds or lies inside the calibration folder, or holds
    the session's photographs (the calibration's report is rewritten whole)."""
    from omnisynth.core.reporting import OutputFolderError, check_apart

    images = record.get("images") if isinstance(record, dict) else None
    photos = [p for p in (images.values() if isinstance(images, dict) else ())
              if isinstance(p, str) and "\x00" not in p]
    try:
        check_apart(out, [("the calibration folder", calibration),
                          *(("the session's photograph", Path(p)) for p in photos)])
    except OutputFolderError as err:
        raise OutputFolderError(f"{err}; the twin's folder must lie outside the calibration "
                                "folder (and not hold it): its report is rewritten whole"
                                ) from None
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")


def check_calibrator(calibration: Path, name: str | None) -> None:
    """Refuse, before the session runs again, a --calibrator the twin cannot render: not in
    the session, failed, or not of the unified model (report.json says)."""
    if name is None:
        return
    from omnisynth.core.files import load_json_capped
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.photos.twin import MAX_SESSION_BYTES

    try:
        entries = load_json_capped(calibration / "report.json", MAX_SESSION_BYTES)[
            "calibrations"]
    except (OSError, ValueError, KeyError, TypeError):
        return  # the session's own checks will say what is wrong
    entry = entries.get(name) if isinstance(entries, dict) else None
    unified = sorted(n for n, e in entries.items() if isinstance(e, dict)
                     and e.get("status") == "ok" and e.get("model") == "omnidir")
    if entry is None or entry.get("status") != "ok" or entry.get("model") != "omnidir":
        why = ("not among the session's calibrators" if entry is None else
               f"failed ({entry.get('reason')})" if entry.get("status") != "ok" else
               f"its model ({entry.get('model')}) is not the unified one omnisynth renders")
        raise ValidationError(f"--calibrator {name}: {why}; choose one of "
                              f"{', '.join(unified) or 'none'}")


def _notes(params: dict[str, dict[str, float]], sections: dict[str, Any]) -> list[str]:
    import numpy as np

    blur = [p["blur_px"] for p in params.values()]
    noise = [p["noise_levels"] for p in params.values()]
    fit = [p["fit_rms_levels"] for p in params.values()]
    return [f"matched blur {np.median(blur):.2f} px (median; {min(blur):.2f} to "
            f"{max(blur):.2f}), noise {np.median(noise):.2f} levels, photometric fit RMS "
            f"{np.median(fit):.2f} levels (median over views)"]


def _twin_markdown(entry: dict[str, Any]) -> str:
    from omnisynth.core.reporting import markdown_table

    rows = [[n, c["real_rms_px"], c["twin_rms_px"], c["ratio"], c["true_error_covered_mean_px"],
             c["true_error_uncovered_mean_px"], c["predicted_sigma_covered_px"],
             c["twin_predicted_sigma_covered_px"]]
            for n, c in entry["comparison"].items()]
    return "\n".join([f"# Twin of a real session ({entry['views']} views, {entry['calibrator']})",
                      "", *markdown_table(["calibrator", "real rms px", "twin rms px",
                                           "twin / real", "true error covered px",
                                           "true error uncovered px",
                                           "real predicted sigma covered px",
                                           "twin predicted sigma covered px"], rows), "",
                      *[f"- {n}" for n in entry["notes"]], ""])
