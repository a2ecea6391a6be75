"""A user's Mitsuba 3 scene file (``[scene] mitsuba = "scene.xml"``) under our sensor.

The file is the spec's input (its text is kept in dataset.json, its sha256 in the run key:
render/spec.py). Its top-level ``<sensor>`` and ``<integrator>`` elements are dropped (our
``omnidir`` sensor and the spec's integrator replace them); everything else is loaded by
Mitsuba itself (``mi.load_string``). Its shapes (with their materials, textures and area
emitters) and its other emitters (environment maps, point and directional lights) join the
spec's scene beside our room, lights and targets, so every ground-truth layer (distance,
position, normal, valid) is computed for its geometry exactly as for our rooms. Mitsuba is
imported only inside :func:`scene_file_objects`.

**The files a scene names** are inputs of the run like the scene file itself, so that a changed
mesh is a new run (render/dataset_format.py: run_key). They are found where Mitsuba names files
(its src/core/xml.cpp and plugins): ``<include filename="...">``, ``<spectrum filename="...">``
and every ``<string name="filename" value="...">`` (obj, ply and serialized meshes, bitmap
textures, environment maps, volume grids, measured BSDFs). The rules, checked when the spec is
read, before anything is rendered:

* each name is a relative path without ``..`` and resolves (symlinks followed) inside the
  scene file's folder, as a regular file: a scene cannot make omnisynth read ``/etc/passwd``
  or a device; names are relative to the scene file's folder, also in included files (Mitsuba
  resolves them all with its file resolver, on which that folder is put first);
* no ``$parameter`` in a file name or in a property's name (Mitsuba substitutes ``<default>``
  values there, so a file name could not be checked), and no ``<path>`` element (it adds
  folders to Mitsuba's search path);
* included files are XML text, embedded in ``inputs`` with their text like the scene file, at
  most MAX_INCLUDE_DEPTH deep (Mitsuba's own MI_XML_INCLUDE_MAX_RECURSION); every other file
  is hashed (sha256, streamed, at most render.spec.MAX_ASSET_BYTES each) and recorded with its
  size and what names it; at most MAX_SCENE_FILES names in all;
* a ``ply`` mesh must start with PLY's magic ``ply`` and a ``serialized`` one with Mitsuba's
  0x041C, checked here so that Mitsuba's loader, which quotes the header it cannot parse,
  never prints a stranger's bytes; Mitsuba's own errors are shown with every quoted text that
  is not a name the scene wrote replaced by ``"..."``.

What Mitsuba loads is the scene as omnisynth checked it: includes are spliced in from their
recorded text and every file name is replaced by its absolute path, and after the load every
hashed file is hashed again: one changed since the spec was read is an error, so every frame of
a run comes from the files its run key names. On a Ray cluster a worker gets the texts with
the spec; the hashed files must be at the same path on every worker, and a worker whose files
differ refuses to render.
"""

from __future__ import annotations

import os
import posixpath
import re
import stat
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from omnisynth.core.reporting import shown
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import DatasetSpec

REPLACED = ("sensor", "integrator")
"""Top-level elements of the file that ours replace."""
MAX_INCLUDE_DEPTH = 15
"""Deepest chain of ``<include>``: Mitsuba's MI_XML_INCLUDE_MAX_RECURSION."""
MAX_SCENE_FILES = 10_000
"""Most file names a scene may hold, includes counted each time they are spliced in: a scene
exported from Blender names a few thousand meshes; an include cycle or fan-out stops here."""
MAGIC = {"ply": (b"ply\n", b"ply\r\n"), "serialized": (b"\x1c\x04",)}
"""The first bytes of a mesh file of each type (PLY's header line; Mitsuba's serialized
format's little-endian uint16 0x041C)."""


class SceneInputs(Protocol):
    """What reads the files a scene names (render.spec.Inputs): text embedded, other files
    hashed, both recorded under their name relative to the spec's folder."""

    def text(self, name: Any, where: str) -> str:
        """The text of file ``name``, recorded."""

    def asset(self, name: str, where: str, what: str, magic: tuple[bytes, ...] = ()) -> None:
        """Hash and record file ``name`` (whose first bytes must be one of ``magic``)."""

    def confined(self, name: str, folder: str, where: str) -> None:
        """SpecError unless ``name`` resolves inside ``folder`` (both relative to the spec)."""


def check_scene_file(text: str, where: str) -> ET.Element:
    """The file's root element; SpecError naming ``where`` unless it is a Mitsuba scene file
    (XML whose root is ``<scene version="...">``)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise SpecError(f"{where}: not an XML file ({err})") from None
    if root.tag != "scene" or "version" not in root.attrib:
        raise SpecError(f"{where}: not a Mitsuba 3 scene file (its root must be <scene "
                        f"version=\"3.0.0\">, got <{shown(root.tag, 40)[1:-1]}>)")
    return root


def read_scene_inputs(files: SceneInputs, name: str, where: str) -> None:
    """Read the scene file ``name`` and every file it names through ``files`` (see the
    module: the rules are checked, included texts and hashes recorded); SpecError naming
    ``where`` and the file for the first rule broken."""
    root = check_scene_file(files.text(name, where), where)

    def include(key: str, label: str) -> str:
        files.confined(key, posixpath.dirname(name), f"{where}: {label}")
        return files.text(key, f"{where}: {label}")

    def asset(key: str, label: str, what: str, kind: str | None) -> str:
        files.confined(key, posixpath.dirname(name), f"{where}: {label}")
        files.asset(key, f"{where}: {label}", what, MAGIC.get(kind or "", ()))
        return key

    _expand(root, name, where, include, asset)


def scene_xml(spec: DatasetSpec) -> str:
    """The scene file as Mitsuba loads it: top-level sensors and integrators dropped, includes
    spliced in from their recorded text, file names replaced by their absolute paths."""
    name = spec.scene.mitsuba
    assert name is not None
    root = check_scene_file(spec.inputs[name]["text"], "scene.mitsuba")
    _expand(root, name, "scene.mitsuba",
            lambda key, label: spec.inputs[key]["text"],
            lambda key, label, what, kind: str(spec.input_path(key).resolve()))
    return ET.tostring(root, encoding="unicode")


_Include = Callable[[str, str], str]
_Asset = Callable[[str, str, str, "str | None"], str]


def _expand(root: ET.Element, scene: str, where: str, include: _Include, asset: _Asset) -> None:
    """Walk the scene ``root`` (file ``scene``, relative to the spec's folder): drop its
    top-level sensors and integrators, splice every ``<include>`` in (its text from
    ``include(key, label)``), replace every file name by ``asset(key, label, what, type)``.
    Keys are the file names relative to the spec's folder (the scene's folder joined with the
    name as written); ``label`` is the file and element a name is in, for messages."""
    folder = posixpath.dirname(scene)
    count = [0]
    version = _major(root.get("version", ""), f"{where}: {scene}")

    def key_of(value: str | None, label: str) -> str:
        count[0] += 1
        if count[0] > MAX_SCENE_FILES:
            raise SpecError(f"{where}: names more than {MAX_SCENE_FILES} files (includes "
                            "counted each time they are spliced in)")
        if not isinstance(value, str) or not value or "\x00" in value:
            raise SpecError(f"{where}: {label}: the file name must be a non-empty path, got "
                            f"{shown(value)}")
        if "$" in value:
            raise SpecError(f"{where}: {label}: {shown(value)}: a $parameter in a file name "
                            "is not supported (write the name itself)")
        parts = value.replace("\\", "/").split("/")
        if value.startswith("/") or ".." in parts or re.match(r"^[A-Za-z]:", value):
            raise SpecError(f"{where}: {label}: {shown(value)}: must name a file inside the "
                            "scene file's folder (a relative path without '..')")
        return posixpath.normpath(posixpath.join(folder, value))

    def walk(parent: ET.Element, label_file: str, depth: int, top: bool) -> None:
        for child in list(parent):
            if top and child.tag in REPLACED:
                parent.remove(child)
                continue
            label = f"{label_file}: {_describe(child, parent)}"
            if child.tag == "path":
                raise SpecError(f"{where}: {label}: <path> elements are not supported (every "
                                "file a scene names must lie in the scene file's folder)")
            if "$" in child.get("name", ""):
                raise SpecError(f"{where}: {label}: a $parameter in a property's name is not "
                                "supported (it could name a file)")
            if child.tag == "include":
                key = key_of(child.get("filename"), label)
                if depth >= MAX_INCLUDE_DEPTH:
                    raise SpecError(f"{where}: {label}: includes nested more than "
                                    f"{MAX_INCLUDE_DEPTH} deep (Mitsuba's limit)")
                spliced = _included(include(key, label), key, version, where)
                walk(spliced, key, depth + 1, top and spliced.tag == "scene")
                index = list(parent).index(child)
                parent.remove(child)
                parts = list(spliced) if spliced.tag == "scene" else [spliced]
                for offset, element in enumerate(parts):
                    parent.insert(index + offset, element)
                continue
            if child.tag == "spectrum" and "filename" in child.attrib:
                child.set("filename", asset(key_of(child.get("filename"), label), label,
                                            "spectrum", None))
            elif child.tag == "string" and child.get("name") == "filename":
                kind = parent.get("type")
                child.set("value", asset(key_of(child.get("value"), label), label,
                                         _describe(parent, None), kind))
            walk(child, label_file, depth, False)

    walk(root, scene, 0, True)


def _included(text: str, key: str, version: int, where: str) -> ET.Element:
    """An included file's root element (a ``<scene>`` whose children are spliced in, or one
    object); its major version must fall on the main file's side of Mitsuba's 2.0 upgrade."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise SpecError(f"{where}: {key}: not an XML file ({err})") from None
    if root.tag == "scene":
        own = _major(root.get("version", ""), f"{where}: {key}") if "version" in root.attrib \
            else version
        if (own < 2) != (version < 2):
            raise SpecError(f"{where}: {key}: version {shown(root.get('version'))} is on the "
                            "other side of Mitsuba's 2.0 syntax change from the main file's; "
                            "give both the same version")
    return root


def _major(version: str, where: str) -> int:
    """The major number of a ``version="3.0.0"`` attribute."""
    parts = version.split(".")
    if len(parts) != 3 or not all(p.isdigit() and len(p) <= 4 for p in parts):
        raise SpecError(f"{where}: version must be three numbers such as \"3.0.0\", got "
                        f"{shown(version)}")
    return int(parts[0])


def _describe(element: ET.Element, parent: ET.Element | None) -> str:
    """``<shape type="ply">`` or ``<string name="filename">`` in a parent, for messages."""
    attrs = " ".join(f'{k}="{shown(element.get(k), 30)[1:-1]}"' for k in ("type", "name")
                     if k in element.attrib and not (k == "name" and parent is None))
    text = f"<{shown(element.tag, 30)[1:-1]}{' ' + attrs if attrs else ''}>"
    return text if parent is None or element.tag != "string" else \
        f"{_describe(parent, None)} {text}"


def file_head(path: Path, size: int) -> bytes:
    """The first ``size`` bytes of regular file ``path`` (opened non-blocking; the kind is
    checked on the descriptor read), for a file's magic."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(0, "not a regular file")
        return os.read(fd, size)
    finally:
        os.close(fd)


def redacted(message: str, allowed: set[str]) -> str:
    """Mitsuba's error with every double-quoted text that is not in ``allowed`` (the scene's
    own names: file names, paths, plugin types) replaced by "..." (a loader quotes the bytes it
    cannot parse), cut to 300 characters."""
    def keep(match: re.Match[str]) -> str:
        inner = match.group(1)
        return match.group(0) if inner in allowed or Path(inner).name in allowed else '"..."'

    text = re.sub(r'"([^"\n]*)"', keep, message)
    return text if len(text) <= 300 else text[:297] + "..."


def scene_file_objects(spec: DatasetSpec) -> dict[str, Any]:
    """The file's shapes and emitters (not those of its shapes), loaded by Mitsuba, as entries
    of a scene dictionary (``mitsuba_shape_K``, ``mitsuba_emitter_K``); SpecError when Mitsuba
    cannot load it or a file it names changed since the spec was read."""
    import mitsuba as mi

    from omnisynth.core.files import UnreadableFileError, sha256_capped

    name = spec.scene.mitsuba
    assert name is not None
    path = spec.input_path(name).resolve()
    xml = scene_xml(spec)
    try:
        loaded = mi.load_string(xml)
    except Exception as err:  # Mitsuba reports a missing file or plugin as RuntimeError
        lines = [line for line in str(err).strip().splitlines() if line.strip()]
        allowed = {name, path.name, str(path), *spec.inputs,
                   *(str(spec.input_path(k).resolve()) for k in spec.inputs),
                   *(Path(k).name for k in spec.inputs),
                   *(e.get("type", "") for e in ET.fromstring(xml).iter())}
        last = redacted(lines[-1].strip(), allowed) if lines else type(err).__name__
        raise SpecError(f"scene.mitsuba: Mitsuba cannot load {path} ({last})") from None
    for key, entry in spec.inputs.items():  # the hashed files as Mitsuba found them
        if "text" in entry:
            continue
        try:
            digest = sha256_capped(spec.input_path(key), int(entry.get("size", 0)))[0]
        except UnreadableFileError as err:
            digest = f"unreadable: {err}"
        if digest != entry["sha256"]:
            raise SpecError(f"scene.mitsuba: {key} changed since the spec was read (now "
                            f"{digest[:60]}, was sha256 {entry['sha256'][:12]}...); run the "
                            "command again: a changed file is a new run")
    objects: dict[str, Any] = {}
    for k, shape in enumerate(loaded.shapes()):
        objects[f"mitsuba_shape_{k}"] = shape
    for k, emitter in enumerate(loaded.emitters()):
        if emitter.get_shape() is None:  # area emitters come with their shapes
            objects[f"mitsuba_emitter_{k}"] = emitter
    return objects
