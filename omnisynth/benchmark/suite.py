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
                                 default all)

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

    def quick_suite(self) -> Suite:
        """The suite --quick runs: the quick seeds and scenarios, views and spp capped."""
        chosen = tuple(Scenario(s.name, s.lens, s.target, min(s.views, self.quick.views),
                                s.off_axis_deg, s.noise)
                       for s in self.scenarios if s.name in self.quick.scenarios)
        dataset = copy.deepcopy(dict(self.dataset))
        render = dict(dataset.get("render", {}))
        render["spp"] = min(int(render.get("spp", 32)), self.quick.spp)
        dataset["render"] = render
        return Suite(self.name + "-quick", self.description, self.quick.seeds, self.calibrators,
                     self.detector, dataset, self.lenses, self.targets, chosen, self.quick,
                     self.source)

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
                                     "quick": {}})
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
    quick = _quick(top["quick"], seeds, names)
    suite = Suite(name, description, seeds, calibrators, top["detector"], dataset, lenses,
                  targets, tuple(scenarios), quick, dict(data))
    for scenario in suite.scenarios:
        for seed in suite.seeds:
            try:
                suite.spec(scenario, seed)
            except SpecError as err:
                raise SuiteError(f"suite.scenarios[{names.index(scenario.name)}] "
                                 f"({scenario.name}, seed {seed}): {err}") from None
    return suite


def _quick(raw: Any, seeds: tuple[int, ...], names: list[str]) -> Quick:
    t = take_table(raw, "suite.quick", {"seeds": [seeds[0]], "views": 10, "spp": 8,
                                        "scenarios": list(names)})
    chosen = tuple(_list(t["scenarios"], "suite.quick.scenarios"))
    unknown = [s for s in chosen if s not in names]
    if unknown:
        raise SuiteError(f"suite.quick.scenarios: unknown {', '.join(map(repr, unknown))}; "
                         f"scenarios: {', '.join(names)}")
    return Quick(seeds=_seeds(t["seeds"], "suite.quick.seeds"),
                 views=integer_field(t["views"], "suite.quick.views", 3, MAX_VIEWS),
                 spp=integer_field(t["spp"], "suite.quick.spp", 1, 65536), scenarios=chosen)


def load_suite(path: str | Path, known_calibrators: list[str]) -> Suite:
    """Read and check a suite file (a file that cannot be read or is not TOML: SuiteError)."""
    try:
        data = read_toml(path)
    except SpecError as err:
        raise SuiteError(re.sub(r"^spec\b", "suite", str(err))) from None
    return parse_suite(data, known_calibrators)
