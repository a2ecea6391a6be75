"""dataset.json's records (render/dataset_format.py): what ``input_files`` says of each file a
dataset was made from, for verify to print."""

from __future__ import annotations

import hashlib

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
