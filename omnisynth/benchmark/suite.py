"""Benchmark suites (TOML) -> validated scenarios, each a dataset spec per seed.

A suite varies one axis at a time around a base case::

    name, description            strings
    seeds                        [N, ...] dataset seeds (poses, noise), integers >= 0
    calibrators                  [NAME, ...] registered calibrators (default: all)
    detector                     "classic" | "sb" (checkerboards; fiducials use their own)
    [dataset]                    what every dataset shares: render, response, noise (the
                                 response.noise a scenario with noise = true gets), scene,
                                 views (tilt_deg, margin_px, max_attempts): the tables of a
                                 dataset spec (render/spec.py), checked by it
    [base]                       lens, target, views (count), off_axis_deg (largest board
                                 centre angle), noise (bool): every scenario's defaults
    [lenses.NAME]                description, camera (a spec's [camera]), distance_scale
    [targets.NAME]               target (a spec's [[targets]] entry, without id), distance
                                 ([min, max] metres from the camera)
    [[scenarios]]                name, and any of the [base] keys to change
    [quick]                      what --quick runs: seeds (default: the first), views (a cap,
                                 default 10), spp (a cap, default 8), scenarios (names,
                                 default all), axes (realism axes' names, default none)
    [realism]                    optional: realism axes around one scenario (below)
        scenario                 the scenario they vary (default "base"); its datasets are
                                 every axis's strength "none"
        detectors                [NAME, ...] checkerboard detectors whose corner error the
                                 realism table gives (default: all; a fiducial target's is
                                 its own detector)
        [[realism.axes.AXIS]]    one strength of axis AXIS (in order, weakest first):
            strength             its name (a folder-name part)
            description          optional
            response, scene,     spec tables deep-merged into the scenario's spec (a table
            render, camera       merges key by key, any other value replaces): a dataset
                                 of its own, rendered and cached like the scenarios'
            image                a benchmark-side degradation of every PNG before detection
                                 and calibration (no render of its own: the scenario's
                                 images): blur_sigma_px (a Gaussian, [0, 20] px) then
                                 jpeg_quality (cv2.imencode, 1-100); see
                                 :class:`ImageTransform`

A realism dataset is named ``<scenario>.<axis>-<strength>-seed<N>``. Vignetting and rendered
defocus are ``camera = { lens = {...} }`` overrides (render/spec_lens.py: the ``vignetting``
and ``defocus`` axes of scenes/benchmark/default.toml); the ``blur`` axis is the image-side
counterpart, a Gaussian of the encoded values at one width for every depth.

The spp is part of what a row measures: the path tracer's Monte Carlo noise sits on every
edge, at about contrast sqrt(p (1 - p) / spp) per pixel (p the share of the pixel's rays on
one side), and a lens aperture spreads it over the whole circle of confusion (each pixel's
spp rays sample the pupil too). So a strength rendered at another spp than its scenario's
needs, in its axis, a strength that changes only ``render`` to that spp (its reference: the
axis's "none" at that spp), or the axis mixes the spp's noise with the effect (SuiteError);
and a strength with an aperture below :data:`APERTURE_SPP_FLOOR` is flagged in the
leaderboard (:meth:`Suite.aperture_undersampled`).

Every field is checked on load; an unknown key or a value outside its range raises
:class:`SuiteError` naming the field (``suite.scenarios[3].views``) and the allowed range.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omnisynth.render.spec import parse_spec, read_toml
from omnisynth.render.spec_fields import SpecError, integer_field, number_field, take_table
from omnisynth.render.spec_types import DatasetSpec
from omnisynth.validate.detection.registry import checkerboard_detectors

MAX_VIEWS = 1000
"""Most views per dataset a suite may ask for (a calibration set of 1000 views is already far
beyond what a calibrator needs; more is a typo)."""
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
"""Scenario, lens and target names: they become folder names."""
SCENARIO_KEYS = ("lens", "target", "views", "off_axis_deg", "noise")


class SuiteError(SpecError):
    """A suite value is wrong; the message names the field and the allowed range."""


@dataclass(frozen=True)
class Scenario:
    """One point of the suite: a lens, a target and the conditions."""

    name: str
    lens: str
    target: str
    views: int
    off_axis_deg: float
    noise: bool


@dataclass(frozen=True)
class Quick:
    seeds: tuple[int, ...]
    views: int
    spp: int
    scenarios: tuple[str, ...]
    axes: tuple[str, ...] = ()


MAX_BLUR_SIGMA_PX = 20.0
"""Largest Gaussian blur a strength may ask for (px; beyond it no corner survives)."""
APERTURE_SPP_FLOOR = 256
"""Fewest samples per pixel at which a rendered aperture's rows measure the defocus rather
than the path tracer's noise (measured on scenes/benchmark/realism.toml's base, R = 10 mm,
circles of confusion 0-2.1 px, classic detector, mean corner error: 0.457 px at 4 spp, 0.112
at 64, 0.067 at 256, where the pinhole at the same 256 spp gives 0.072; omnisynth's
board-aligned projection difference 1.02, 0.23, 0.17 px)."""
OVERRIDE_TABLES = ("response", "scene", "render", "camera")
"""The spec tables a realism strength may override (``camera``: e.g. its ``lens`` sub-table,
render/spec_lens.py: vignetting, aperture, PSF)."""


@dataclass(frozen=True)
class ImageTransform:
    """A degradation of a rendered 8-bit PNG before detection (runner.transform_image):
    a Gaussian blur of ``blur_sigma_px`` (cv2.GaussianBlur, sigma in px, kernel
    2 ceil(4 sigma) + 1 wide, reflected border; on the encoded values, not linear light: a
    stand-in for the sensor's defocus, which blurs radiance), then a JPEG round trip at
    ``jpeg_quality`` (cv2.imencode/imdecode, libjpeg's default 4:2:0 chroma), stored again as
    a lossless PNG."""

    blur_sigma_px: float = 0.0
    jpeg_quality: int | None = None

    def record(self) -> dict[str, Any]:
        """What it is, for result keys and leaderboard.json."""
        return {"blur_sigma_px": self.blur_sigma_px, "jpeg_quality": self.jpeg_quality}


@dataclass(frozen=True)
class Strength:
    """One strength of a realism axis: spec overrides (a dataset of its own) and/or an
    image transform of the scenario's (or its own) images."""

    name: str
    description: str
    overrides: Mapping[str, Any]
    image: ImageTransform | None


@dataclass(frozen=True)
class Axis:
    name: str
    strengths: tuple[Strength, ...]


@dataclass(frozen=True)
class Realism:
    scenario: str
    detectors: tuple[str, ...]
    axes: tuple[Axis, ...]


@dataclass(frozen=True)
class RealismItem:
    """One realism dataset: ``name``, the axis and strength at ``seed``; ``source``, the
    dataset folder it reads (its own when the strength overrides the spec, else the
    scenario's)."""

    name: str
    axis: str
    strength: Strength
    seed: int
    source: str


def merged(base: Mapping[str, Any], change: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``change`` deep-merged: a table merges key by key, any other value
    (arrays included) replaces."""
    out = copy.deepcopy(dict(base))
    for key, value in change.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    seeds: tuple[int, ...]
    calibrators: tuple[str, ...]
    detector: str
    dataset: Mapping[str, Any]
    lenses: Mapping[str, Mapping[str, Any]]
    targets: Mapping[str, Mapping[str, Any]]
    scenarios: tuple[Scenario, ...]
    quick: Quick
    source: Mapping[str, Any]
    realism: Realism | None = None

    def quick_suite(self) -> Suite:
        """The suite --quick runs: the quick seeds and scenarios, views and spp capped, and
        only the quick realism axes (none by default)."""
        chosen = tuple(Scenario(s.name, s.lens, s.target, min(s.views, self.quick.views),
                                s.off_axis_deg, s.noise)
                       for s in self.scenarios if s.name in self.quick.scenarios)
        dataset = copy.deepcopy(dict(self.dataset))
        render = dict(dataset.get("render", {}))
        render["spp"] = min(int(render.get("spp", 32)), self.quick.spp)
        dataset["render"] = render
        realism = None
        if self.realism is not None and self.quick.axes:
            realism = Realism(self.realism.scenario, self.realism.detectors,
                              tuple(a for a in self.realism.axes if a.name in self.quick.axes))
        return Suite(self.name + "-quick", self.description, self.quick.seeds, self.calibrators,
                     self.detector, dataset, self.lenses, self.targets, chosen, self.quick,
                     self.source, realism)

    def scenario(self, name: str) -> Scenario:
        """The scenario called ``name``."""
        return next(s for s in self.scenarios if s.name == name)

    def realism_items(self) -> list[RealismItem]:
        """Every realism dataset, axis by axis, strength by strength, seed by seed."""
        if self.realism is None:
            return []
        around = self.scenario(self.realism.scenario)
        items = []
        for axis in self.realism.axes:
            for strength in axis.strengths:
                for seed in self.seeds:
                    name = f"{around.name}.{axis.name}-{strength.name}-seed{seed}"
                    source = name if strength.overrides else self.dataset_name(around, seed)
                    items.append(RealismItem(name, axis.name, strength, seed, source))
        return items

    def realism_spec_table(self, item: RealismItem) -> dict[str, Any]:
        """The spec table of a realism dataset with spec overrides: the scenario's at the
        seed with the strength's tables merged in."""
        around = self.scenario(self.realism.scenario)
        table = merged(self.spec_table(around, item.seed), item.strength.overrides)
        table["name"] = item.name
        table["description"] += f"; realism axis {item.axis} at {item.strength.name}"
        return table

    def strength_spec(self, strength: Strength) -> DatasetSpec:
        """The parsed spec a strength renders (its scenario's at the first seed with the
        strength's overrides; the scenario's own for an image transform)."""
        around = self.scenario(self.realism.scenario)
        return parse_spec(merged(self.spec_table(around, self.seeds[0]), strength.overrides))

    def aperture_undersampled(self, strength: Strength) -> int | None:
        """The spp of a strength rendered through a lens aperture (any camera with R > 0) at
        fewer than :data:`APERTURE_SPP_FLOOR` samples per pixel, else None."""
        spec = self.strength_spec(strength)
        if any(c.lens.has_aperture for c in spec.frame_cameras) and \
                spec.render.spp < APERTURE_SPP_FLOOR:
            return spec.render.spp
        return None

    def dataset_name(self, scenario: Scenario, seed: int) -> str:
        return f"{scenario.name}-seed{seed}"

    def spec(self, scenario: Scenario, seed: int) -> DatasetSpec:
        """The dataset spec of ``scenario`` at ``seed`` (checked by render/spec.py)."""
        return parse_spec(self.spec_table(scenario, seed))

    def spec_table(self, scenario: Scenario, seed: int) -> dict[str, Any]:
        lens, target = self.lenses[scenario.lens], self.targets[scenario.target]
        response = dict(self.dataset.get("response", {}))
        if scenario.noise and "noise" in self.dataset:
            response["noise"] = dict(self.dataset["noise"])
        scale = lens["distance_scale"]
        views = {"mode": "around_target", "target": "board", "count": scenario.views,
                 "distance": [target["distance"][0] * scale, target["distance"][1] * scale],
                 "off_axis_deg": [0.0, scenario.off_axis_deg],
                 **dict(self.dataset.get("views", {}))}
        table: dict[str, Any] = {
            "name": self.dataset_name(scenario, seed),
            "description": f"benchmark {self.name}: {scenario.name} (lens {scenario.lens}, "
                           f"target {scenario.target}, {scenario.views} views, off-axis to "
                           f"{scenario.off_axis_deg:g} deg, noise "
                           f"{'on' if scenario.noise else 'off'})",
            "seed": seed, "camera": dict(lens["camera"]), "response": response,
            "targets": [{"id": "board", **dict(target["target"])}], "views": views}
        for key in ("render", "scene"):
            if key in self.dataset:
                table[key] = copy.deepcopy(dict(self.dataset[key]))
        return table


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not NAME_PATTERN.match(value):
        raise SuiteError(f"{where}: must be a name of 1-64 letters, digits, '_', '.', '-' "
                         f"(starting with a letter or digit), got {value!r}")
    return value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise SuiteError(f"{where}: must be a string, got {value!r}")
    return value


def _bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise SuiteError(f"{where}: must be true or false, got {value!r}")
    return value


def _list(value: Any, where: str) -> list[Any]:
    if not isinstance(value, list) or not value:
        raise SuiteError(f"{where}: must be a non-empty array, got {value!r}")
    return value


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    seeds = tuple(integer_field(v, f"{where}[{k}]", 0) for k, v in
                  enumerate(_list(value, where)))
    if len(set(seeds)) != len(seeds):
        raise SuiteError(f"{where}: seeds must differ, got {list(seeds)}")
    return seeds


def _conditions(table: Mapping[str, Any], where: str, lenses: Mapping, targets: Mapping,
                defaults: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(defaults)
    for key in SCENARIO_KEYS:
        if key not in table:
            continue
        value, at = table[key], f"{where}.{key}"
        if key == "lens":
            if value not in lenses:
                raise SuiteError(f"{at}: {value!r} is not a lens of the suite; lenses: "
                                 f"{', '.join(sorted(lenses))}")
        elif key == "target":
            if value not in targets:
                raise SuiteError(f"{at}: {value!r} is not a target of the suite; targets: "
                                 f"{', '.join(sorted(targets))}")
        elif key == "views":
            value = integer_field(value, at, 3, MAX_VIEWS)
        elif key == "off_axis_deg":
            value = number_field(value, at, 0.0, 180.0, lo_open=True)
        else:
            value = _bool(value, at)
        out[key] = value
    return out


def _lenses(raw: Any) -> dict[str, dict[str, Any]]:
    if not isinstance(raw, Mapping) or not raw:
        raise SuiteError("suite.lenses: must be a non-empty table of [lenses.NAME] tables")
    out = {}
    for name, table in raw.items():
        where = f"suite.lenses.{_name(name, 'suite.lenses')}"
        t = take_table(table, where, {"description": "", "camera": ..., "distance_scale": 1.0})
        _string(t["description"], f"{where}.description")
        t["distance_scale"] = number_field(t["distance_scale"], f"{where}.distance_scale",
                                           0.0, 100.0, lo_open=True)
        if not isinstance(t["camera"], Mapping):
            raise SuiteError(f"{where}.camera: must be a table of camera parameters")
        out[name] = t
    return out


def _targets(raw: Any) -> dict[str, dict[str, Any]]:
    if not isinstance(raw, Mapping) or not raw:
        raise SuiteError("suite.targets: must be a non-empty table of [targets.NAME] tables")
    out = {}
    for name, table in raw.items():
        where = f"suite.targets.{_name(name, 'suite.targets')}"
        t = take_table(table, where, {"target": ..., "distance": ...})
        if not isinstance(t["target"], Mapping) or "id" in t["target"]:
            raise SuiteError(f"{where}.target: must be a table of target fields (a spec's "
                             "[[targets]] entry without id)")
        d = t["distance"]
        if not (isinstance(d, list) and len(d) == 2):
            raise SuiteError(f"{where}.distance: must be [min, max] metres, got {d!r}")
        lo = number_field(d[0], f"{where}.distance[0]", 1e-3, 1e3)
        hi = number_field(d[1], f"{where}.distance[1]", lo, 1e3)
        t["distance"] = [lo, hi]
        out[name] = t
    return out


def parse_suite(data: Mapping[str, Any], known_calibrators: list[str]) -> Suite:
    """A checked suite (see the module docstring); every scenario's spec is parsed at every
    seed here, so a suite that would fail to render fails before anything is written."""
    top = take_table(data, "suite", {"name": ..., "description": "", "seeds": ...,
                                     "calibrators": list(known_calibrators),
                                     "detector": "classic", "dataset": {}, "base": ...,
                                     "lenses": ..., "targets": ..., "scenarios": ...,
                                     "quick": {}, "realism": None})
    name = _name(top["name"], "suite.name")
    description = _string(top["description"], "suite.description")
    seeds = _seeds(top["seeds"], "suite.seeds")
    calibrators = tuple(_list(top["calibrators"], "suite.calibrators"))
    unknown = [c for c in calibrators if c not in known_calibrators]
    if unknown:
        raise SuiteError(f"suite.calibrators: unknown {', '.join(map(repr, unknown))}; known: "
                         f"{', '.join(known_calibrators)}")
    if len(set(calibrators)) != len(calibrators):
        raise SuiteError("suite.calibrators: a calibrator is listed twice")
    if top["detector"] not in checkerboard_detectors():
        raise SuiteError(f"suite.detector: must be one of "
                         f"{', '.join(checkerboard_detectors())}, got "
                         f"{top['detector']!r}")
    dataset = take_table(top["dataset"], "suite.dataset",
                         {"render": {}, "response": {}, "noise": None, "scene": {},
                          "views": {}})
    dataset = {k: v for k, v in dataset.items() if v is not None}
    take_table(dataset["views"], "suite.dataset.views",
               {"tilt_deg": None, "margin_px": None, "max_attempts": None})
    if isinstance(dataset.get("response"), Mapping) and "noise" in dataset["response"]:
        raise SuiteError("suite.dataset.response.noise: give the noise as suite.dataset.noise "
                         "(scenarios switch it on and off with noise = true/false)")
    lenses, targets = _lenses(top["lenses"]), _targets(top["targets"])
    base_table = take_table(top["base"], "suite.base", dict.fromkeys(SCENARIO_KEYS, ...))
    base = _conditions(base_table, "suite.base", lenses, targets, {})
    scenarios = []
    for k, raw in enumerate(_list(top["scenarios"], "suite.scenarios")):
        where = f"suite.scenarios[{k}]"
        t = take_table(raw, where, {"name": ..., **dict.fromkeys(SCENARIO_KEYS, None)})
        t = {key: v for key, v in t.items() if v is not None}
        conditions = _conditions(t, where, lenses, targets, base)
        scenarios.append(Scenario(name=_name(t["name"], f"{where}.name"), **conditions))
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise SuiteError(f"suite.scenarios: two scenarios are called "
                         f"{max(names, key=names.count)!r}")
    realism = _realism(top["realism"], names) if top["realism"] is not None else None
    quick = _quick(top["quick"], seeds, names, realism)
    suite = Suite(name, description, seeds, calibrators, top["detector"], dataset, lenses,
                  targets, tuple(scenarios), quick, dict(data), realism)
    for scenario in suite.scenarios:
        for seed in suite.seeds:
            try:
                suite.spec(scenario, seed)
            except SpecError as err:
                raise SuiteError(f"suite.scenarios[{names.index(scenario.name)}] "
                                 f"({scenario.name}, seed {seed}): {err}") from None
    datasets = {suite.dataset_name(s, seed) for s in suite.scenarios for seed in suite.seeds}
    for item in suite.realism_items():
        where = f"suite.realism.axes.{item.axis} ({item.strength.name}, seed {item.seed})"
        if item.name in datasets:
            raise SuiteError(f"{where}: its dataset name {item.name!r} is a scenario's; "
                             "rename the axis, the strength or the scenario")
        if item.strength.overrides:
            try:
                parse_spec(suite.realism_spec_table(item))
            except SpecError as err:
                raise SuiteError(f"{where}: {err}") from None
    if suite.realism is not None:
        _check_spp_references(suite)
    return suite


def _check_spp_references(suite: Suite) -> None:
    """SuiteError where a strength renders at another spp than its scenario and its axis has
    no strength that changes only ``render`` to that spp (the module docstring: its
    reference; such a strength is its own)."""
    around = suite.spec(suite.scenario(suite.realism.scenario), suite.seeds[0]).render.spp
    for axis in suite.realism.axes:
        spp = {s.name: suite.strength_spec(s).render.spp for s in axis.strengths}
        references = {spp[s.name] for s in axis.strengths
                      if set(s.overrides) == {"render"} and s.image is None}
        for k, strength in enumerate(axis.strengths):
            n = spp[strength.name]
            if n != around and n not in references:
                raise SuiteError(
                    f"suite.realism.axes.{axis.name}[{k}] ({strength.name}): renders at {n} "
                    f"spp, its scenario at {around}; add to the axis a strength that changes "
                    f"only render (render = {{ spp = {n} }}), its reference at that spp, or "
                    "the rows mix the spp's path-tracing noise with the effect")


def _image_transform(raw: Any, where: str) -> ImageTransform:
    t = take_table(raw, where, {"blur_sigma_px": 0.0, "jpeg_quality": None})
    blur = number_field(t["blur_sigma_px"], f"{where}.blur_sigma_px", 0.0, MAX_BLUR_SIGMA_PX)
    quality = (None if t["jpeg_quality"] is None
               else integer_field(t["jpeg_quality"], f"{where}.jpeg_quality", 1, 100))
    if blur == 0.0 and quality is None:
        raise SuiteError(f"{where}: changes nothing; give blur_sigma_px > 0 or jpeg_quality "
                         "(1-100)")
    return ImageTransform(blur, quality)


def _strength(raw: Any, where: str) -> Strength:
    t = take_table(raw, where, {"strength": ..., "description": "", "image": None,
                                **dict.fromkeys(OVERRIDE_TABLES, None)})
    name = _name(t["strength"], f"{where}.strength")
    if name == "none":
        raise SuiteError(f"{where}.strength: 'none' is the scenario itself (every axis's "
                         "first row); name a strength that changes something")
    overrides = {}
    for key in OVERRIDE_TABLES:
        if t[key] is not None:
            if not isinstance(t[key], Mapping) or not t[key]:
                raise SuiteError(f"{where}.{key}: must be a non-empty table of the spec's "
                                 f"[{key}] fields")
            overrides[key] = dict(t[key])
    image = None if t["image"] is None else _image_transform(t["image"], f"{where}.image")
    if not overrides and image is None:
        raise SuiteError(f"{where}: give at least one of {', '.join(OVERRIDE_TABLES)} (spec "
                         "overrides) or image (a benchmark-side transform)")
    return Strength(name, _string(t["description"], f"{where}.description"), overrides,
                    image)


def _realism(raw: Any, names: list[str]) -> Realism:
    t = take_table(raw, "suite.realism", {"scenario": "base",
                                          "detectors": list(checkerboard_detectors()),
                                          "axes": ...})
    if t["scenario"] not in names:
        raise SuiteError(f"suite.realism.scenario: {t['scenario']!r} is not a scenario; "
                         f"scenarios: {', '.join(names)}")
    detectors = tuple(_list(t["detectors"], "suite.realism.detectors"))
    bad = [d for d in detectors if d not in checkerboard_detectors()]
    if bad or len(set(detectors)) != len(detectors):
        raise SuiteError(f"suite.realism.detectors: must be distinct names of "
                         f"{', '.join(checkerboard_detectors())}, got {list(detectors)!r}")
    if not isinstance(t["axes"], Mapping) or not t["axes"]:
        raise SuiteError("suite.realism.axes: must be a non-empty table of "
                         "[[realism.axes.AXIS]] strengths")
    axes = []
    for axis, strengths in t["axes"].items():
        where = f"suite.realism.axes.{_name(axis, 'suite.realism.axes')}"
        if not isinstance(strengths, list) or not strengths:
            raise SuiteError(f"{where}: must be a non-empty array of [[{where[6:]}]] "
                             "strengths")
        chosen = tuple(_strength(s, f"{where}[{k}]") for k, s in enumerate(strengths))
        seen = [s.name for s in chosen]
        if len(set(seen)) != len(seen):
            raise SuiteError(f"{where}: two strengths are called "
                             f"{max(seen, key=seen.count)!r}")
        axes.append(Axis(axis, chosen))
    return Realism(t["scenario"], detectors, tuple(axes))


def _quick(raw: Any, seeds: tuple[int, ...], names: list[str],
           realism: Realism | None) -> Quick:
    t = take_table(raw, "suite.quick", {"seeds": [seeds[0]], "views": 10, "spp": 8,
                                        "scenarios": list(names), "axes": []})
    chosen = tuple(_list(t["scenarios"], "suite.quick.scenarios"))
    unknown = [s for s in chosen if s not in names]
    if unknown:
        raise SuiteError(f"suite.quick.scenarios: unknown {', '.join(map(repr, unknown))}; "
                         f"scenarios: {', '.join(names)}")
    axes = t["axes"]
    known = [a.name for a in realism.axes] if realism is not None else []
    if not isinstance(axes, list) or any(a not in known for a in axes):
        raise SuiteError(f"suite.quick.axes: must be an array of realism axes' names "
                         f"({', '.join(known) or 'the suite has none'}), got {axes!r}")
    if axes and realism.scenario not in chosen:
        raise SuiteError(f"suite.quick.axes: the realism scenario {realism.scenario!r} must "
                         "be one of suite.quick.scenarios (its datasets are the axes' 'none')")
    return Quick(seeds=_seeds(t["seeds"], "suite.quick.seeds"),
                 views=integer_field(t["views"], "suite.quick.views", 3, MAX_VIEWS),
                 spp=integer_field(t["spp"], "suite.quick.spp", 1, 65536), scenarios=chosen,
                 axes=tuple(axes))


def load_suite(path: str | Path, known_calibrators: list[str]) -> Suite:
    """Read and check a suite file (a file that cannot be read or is not TOML: SuiteError)."""
    try:
        data = read_toml(path)
    except SpecError as err:
        raise SuiteError(re.sub(r"^spec\b", "suite", str(err))) from None
    return parse_suite(data, known_calibrators)
