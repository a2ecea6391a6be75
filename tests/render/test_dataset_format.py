"""dataset.json's records (render/dataset_format.py): what ``input_files`` says of each file a
dataset was made from, for verify to print."""

from __future__ import annotations

import hashlib
from typing import Any

from omnisynth.render.dataset_format import input_files


def _record(**inputs) -> dict:
    return {"spec": {"scene": {"mitsuba": "scene.xml"}}, "inputs": inputs}


SCENE = ('<scene version="3.0.0"><shape type="obj"><string name="filename" value="m.obj"/>'
         '</shape><shape type="ply"><string name="filename" value="old.ply"/></shape></scene>')


def test_embedded_hashed_unrecorded_and_malformed_inputs_are_told_apart(tmp_path):
    mesh = b"v 0 0 1\n"
    record = _record(**{
        "scene.xml": {"sha256": hashlib.sha256(SCENE.encode()).hexdigest(), "text": SCENE},
        "m.obj": {"sha256": hashlib.sha256(mesh).hexdigest(), "size": len(mesh),
                  "what": '<shape type="obj">'},
        "edited.tum": {"sha256": "0" * 64, "text": "1 0 0 0 0 0 0 1\n"},
        "broken": "not an entry"})
    files = {f.name: f for f in input_files(record)}
    assert files["scene.xml"].embedded and files["scene.xml"].checkable
    assert not files["edited.tum"].checkable and "does not match" in files["edited.tum"].note
    assert not files["m.obj"].embedded and not files["m.obj"].checkable
    assert "only its sha256 is in dataset.json" in files["m.obj"].note
    assert files["broken"].sha256 is None and "malformed" in files["broken"].note
    assert files["old.ply"].sha256 is None and "not recorded" in files["old.ply"].note
    (tmp_path / "m.obj").write_bytes(mesh)  # where the spec's folder is known
    assert {f.name: f for f in input_files(record, tmp_path)}["m.obj"].checkable
    (tmp_path / "m.obj").write_bytes(b"v 0 0 2\n")
    changed = {f.name: f for f in input_files(record, tmp_path)}["m.obj"]
    assert not changed.checkable and "differs" in changed.note


def test_a_hostile_record_gives_a_list_not_an_exception():
    for record in (None, [], {"inputs": []}, {"inputs": {"x": {"sha256": 3}}},
                   {"spec": {"scene": {"mitsuba": "s.xml"}},
                    "inputs": {"s.xml": {"sha256": "a", "text": "<scene"}}}):
        assert isinstance(input_files(record), list)


# ---------------------------------------------------------------------------------------------
# the IMU's files and record (imu_files, imu_record, frame_motion)
# ---------------------------------------------------------------------------------------------


def _read_csv(data: bytes) -> tuple[str, Any, Any]:
    """(header, stamps (K,) int, values (K, n)) of a CSV the writer made."""
    import numpy as np

    lines = data.decode().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    return (lines[0], np.array([int(r[0]) for r in rows]),
            np.array([[float(v) for v in r[1:]] for r in rows]))


def test_the_imu_files_are_the_simulation_of_the_spec_with_every_digit():
    import numpy as np

    from omnisynth.render.dataset_format import (
        IMU_DATA,
        IMU_DATA_HEADER,
        IMU_TRUTH,
        imu_files,
        imu_record,
        imu_seed,
    )
    from omnisynth.render.imu import ImuNoise, simulate_imu
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    spec = parse_spec(imu_data())
    files, span = imu_files(spec)
    imu = spec.imu
    expected = simulate_imu(
        spec.views.spline, 200.0, duration_s=0.2, T_body_imu=imu.T_rig_imu, gravity=imu.gravity,
        noise=ImuNoise(2e-3, 3e-3, 1.7e-4, 2e-5), accel_bias0=imu.accel_bias,
        gyro_bias0=imu.gyro_bias, seed=imu_seed(5))
    header, t, values = _read_csv(files[IMU_DATA])
    assert header == IMU_DATA_HEADER and header.startswith("#timestamp [ns],w_RS_S_x")
    assert np.array_equal(t, expected.timestamps_ns) and len(t) == 41  # 0.2 s at 200 Hz
    assert span == {"samples": 41, "first_ns": 0, "last_ns": 200_000_000}
    assert np.array_equal(values, np.hstack([expected.gyro, expected.accel]))  # bit for bit
    _, t2, truth = _read_csv(files[IMU_TRUTH])
    assert np.array_equal(t2, t) and truth.shape == (41, 22)
    assert np.array_equal(truth[:, :6], np.hstack([expected.gyro_true, expected.accel_true]))
    assert np.array_equal(truth[:, 16:], np.hstack([expected.gyro_bias, expected.accel_bias]))
    assert np.allclose(np.linalg.norm(truth[:, 9:13], axis=1), 1.0, atol=1e-15)
    digests = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
    record = imu_record(spec, digests, span)
    assert record["rate_hz"] == 200.0 and record["gravity"] == [0.0, 9.80665, 0.0]
    assert record["noise"]["gyroscope_random_walk"] == 2e-5 and record["seed"] == imu_seed(5)
    assert record["sha256"] == digests and record["files"] == {"data": IMU_DATA,
                                                               "truth": IMU_TRUTH}
    assert np.array_equal(record["T_rig_imu"], imu.T_rig_imu)


def test_the_imu_seed_follows_the_spec_seed_and_differs_from_it():
    from omnisynth.render.dataset_format import imu_seed

    assert imu_seed(5) == imu_seed(5) != imu_seed(6)
    assert imu_seed(5) not in (5, 6) and 0 <= imu_seed(5) < 2**63


def test_the_truth_is_the_imus_pose_and_velocity_on_the_spline():
    """truth.csv's p, q, v against the spline evaluated here: p_WI = p + R r, R_WI = R R_ri,
    v_WI = v + R (w x r) (render/imu.py's formulas), to 17-digit printing (1e-15)."""
    import numpy as np

    from omnisynth.core.geometry import quaternion_to_rotation
    from omnisynth.render.dataset_format import IMU_TRUTH, frame_motion, imu_files
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    spec = parse_spec(imu_data())
    _, t, truth = _read_csv(imu_files(spec)[0][IMU_TRUTH])
    state = spec.views.spline.evaluate(t)
    r, rot_ri = spec.imu.T_rig_imu[:3, 3], spec.imu.T_rig_imu[:3, :3]
    np.testing.assert_allclose(truth[:, 6:9], state.position + state.rotation @ r, atol=1e-15)
    for k in range(len(t)):
        np.testing.assert_allclose(quaternion_to_rotation(truth[k, 9:13]),
                                   state.rotation[k] @ rot_ri, atol=1e-14)
    v = state.velocity + np.einsum("mij,mj->mi", state.rotation, np.cross(state.omega_body, r))
    np.testing.assert_allclose(truth[:, 13:16], v, atol=1e-14)
    motion = frame_motion(spec)
    assert sorted(motion) == list(spec.views.timestamps_ns)
    frame_state = spec.views.spline.evaluate(np.array(spec.views.timestamps_ns))
    assert np.array_equal([m["v_world_rig"] for m in motion.values()], frame_state.velocity)
    assert np.array_equal([m["omega_rig"] for m in motion.values()], frame_state.omega_body)


def test_frames_of_other_views_carry_no_motion():
    from omnisynth.render.dataset_format import frame_motion
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    data = imu_data(interpolation="catmull-rom")
    del data["imu"]
    assert frame_motion(parse_spec(data)) == {}


def test_a_timed_cameras_records_carry_its_timing_and_the_corners_times():
    import numpy as np

    from omnisynth.render.dataset_format import frame_record, timing_record
    from omnisynth.render.scene import build_frames
    from omnisynth.render.spec import parse_spec
    from tests.render.test_frame_renderer import moving_spec

    spec = parse_spec(moving_spec({"shutter": "rolling", "line_delay": 5e-5,
                                   "time_offset": 0.002}))
    frame = build_frames(spec)[1]
    record = frame_record(frame)
    assert record["t_frame_ns"] == record["timestamp_ns"] + 2_000_000 == frame.time_ns
    times = record["targets"][0]["corner_times_ns"]
    valid = record["targets"][0]["corners_valid"]
    assert all((t is None) == (not ok) for t, ok in zip(times, valid, strict=True))
    rows = [p[1] for p, ok in zip(record["targets"][0]["corners_px"], valid, strict=True) if ok]
    assert np.allclose([t for t in times if t is not None], np.array(rows) * 50_000)
    timing = timing_record(spec.camera_timing)
    assert {k: timing[k] for k in ("time_offset", "exposure", "shutter", "line_delay")} == {
        "time_offset": 0.002, "exposure": 0.0, "shutter": "rolling", "line_delay": 5e-5}
    plain = frame_record(build_frames(parse_spec(moving_spec()))[1])
    assert "t_frame_ns" not in plain and "corner_times_ns" not in plain["targets"][0]
