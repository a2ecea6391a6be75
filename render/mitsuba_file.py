"""A user's Mitsuba 3 scene file (``[scene] mitsuba = "scene.xml"``) under our sensor.

The file is the spec's input (its text is kept in dataset.json, its sha256 in the run key:
render/spec.py). Its top-level ``<sensor>`` and ``<integrator>`` elements are dropped (our
``omnidir`` sensor and the spec's integrator replace them); everything else is loaded by
Mitsuba itself (``mi.load_string``), with the file's folder first on Mitsuba's file resolver so
that meshes and textures it names relative to itself are found. Its shapes (with their
materials, textures and area emitters) and its other emitters (environment maps, point and
directional lights) join the spec's scene beside our room, lights and targets, so every
ground-truth layer (distance, position, normal, valid) is computed for its geometry exactly
as for our rooms. Mitsuba is imported only inside :func:`scene_file_objects`.

On a Ray cluster a worker gets the file's text with the spec; files the scene names (meshes,
textures) must be readable at the same path on every worker.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import DatasetSpec

REPLACED = ("sensor", "integrator")
"""Top-level elements of the file that ours replace."""


def check_scene_file(text: str, where: str) -> ET.Element:
    """The file's root element; SpecError naming ``where`` unless it is a Mitsuba scene file
    (XML whose root is ``<scene version="...">``)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise SpecError(f"{where}: not an XML file ({err})") from None
    if root.tag != "scene" or "version" not in root.attrib:
        raise SpecError(f"{where}: not a Mitsuba 3 scene file (its root must be <scene "
                     f"version=\"3.0.0\">, got <{root.tag}>)")
    return root


def without_sensors(text: str) -> str:
    """The file's XML without its top-level sensors and integrators."""
    root = ET.fromstring(text)
    for child in list(root):
        if child.tag in REPLACED:
            root.remove(child)
    return ET.tostring(root, encoding="unicode")


def scene_file_objects(spec: DatasetSpec) -> dict[str, Any]:
    """The file's shapes and emitters (not those of its shapes), loaded by Mitsuba, as entries
    of a scene dictionary (``mitsuba_shape_K``, ``mitsuba_emitter_K``)."""
    import mitsuba as mi

    name = spec.scene.mitsuba
    assert name is not None
    path = spec.input_path(name).resolve()
    resolver = mi.file_resolver()
    folder = str(path.parent)
    if not any(str(p) == folder for p in resolver):
        resolver.prepend(folder)
    try:
        loaded = mi.load_string(without_sensors(spec.inputs[name]["text"]))
    except Exception as err:  # Mitsuba reports a missing file or plugin as RuntimeError
        lines = [line for line in str(err).strip().splitlines() if line.strip()]
        raise SpecError(f"scene.mitsuba: Mitsuba cannot load {path} "
                     f"({lines[-1].strip() if lines else type(err).__name__})") from None
    objects: dict[str, Any] = {}
    for k, shape in enumerate(loaded.shapes()):
        objects[f"mitsuba_shape_{k}"] = shape
    for k, emitter in enumerate(loaded.emitters()):
        if emitter.get_shape() is None:  # area emitters come with their shapes
            objects[f"mitsuba_emitter_{k}"] = emitter
    return objects
