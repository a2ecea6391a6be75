"""Benchmark suites (omnisynth/benchmark/suite.py): the realism axes, their datasets and
their checks (the scenarios' checks: tests/commands/test_bad_inputs.py)."""

from __future__ import annotations

import pytest

from omnisynth.benchmark.suite import (
    APERTURE_SPP_FLOOR,
    SuiteError,
    load_suite,
    merged,
    parse_suite,
)
from omnisynth.render.spec import read_toml
from omnisynth.render.spec_fields import SpecError
from omnisynth.validate.calibrators import registry as backends
from tests.conftest import SCENES

DEFAULT = SCENES / "benchmark" / "default.toml"
QUICK = SCENES / "benchmark" / "quick.toml"
REALISM = SCENES / "benchmark" / "realism.toml"


def with_realism(realism, **changes):
    data = read_toml(QUICK)
    data["realism"] = realism
    data.update(changes)
    return data


BLUR = {"axes": {"blur": [{"strength": "1px", "image": {"blur_sigma_px": 1.0}},
                          {"strength": "3px", "image": {"blur_sigma_px": 3.0}}]}}


def test_a_realism_axis_is_one_dataset_per_strength_and_seed_around_its_scenario():
    suite = parse_suite(with_realism({**BLUR, "axes": {
        **BLUR["axes"], "bayer": [{"strength": "vng", "response": {
            "bayer": {"pattern": "RGGB", "output": "vng"}}}]}}), backends.names())
    items = suite.realism_items()
    assert [i.name for i in items] == ["base.blur-1px-seed7", "base.blur-3px-seed7",
                                       "base.bayer-vng-seed7"]
    # an image transform reads the scenario's dataset, a spec override renders its own
    assert [i.source for i in items] == ["base-seed7", "base-seed7", "base.bayer-vng-seed7"]
    table = suite.realism_spec_table(items[2])
    base = suite.spec_table(suite.scenario("base"), 7)
    assert table["response"]["bayer"] == {"pattern": "RGGB", "output": "vng"}
    assert table["response"]["noise"] == base["response"]["noise"]  # merged, not replaced
    assert {k: v for k, v in table.items() if k not in ("response", "name", "description")
            } == {k: v for k, v in base.items() if k not in ("response", "name",
                                                             "description")}
    assert suite.realism.detectors == ("classic", "sb")


def test_a_camera_override_merges_into_the_lens_camera():
    suite = parse_suite(with_realism({"axes": {"xi": [
        {"strength": "2.9", "camera": {"xi": 2.9}}]}}), backends.names())
    (item,) = suite.realism_items()
    camera = suite.realism_spec_table(item)["camera"]
    assert camera == {**suite.lenses["orifl190"]["camera"], "xi": 2.9}
    assert suite.lenses["orifl190"]["camera"]["xi"] == 2.916  # the lens itself unchanged


def test_merged_merges_tables_and_replaces_everything_else():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 2}
    out = merged(base, {"a": {"c": [3]}, "e": {"f": 1}})
    assert out == {"a": {"b": 1, "c": [3]}, "d": 2, "e": {"f": 1}}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 2}  # untouched


def test_the_shipped_suites_axes_parse_and_quick_runs_none_of_them():
    default = load_suite(DEFAULT, backends.names())
    assert default.realism is not None and default.realism.scenario == "base"
    assert {a.name for a in default.realism.axes} >= {"blur", "jpeg", "bayer", "noise",
                                                      "fixed_pattern", "low_light", "clutter",
                                                      "vignetting", "defocus"}
    quick = default.quick_suite()
    assert quick.realism is None and quick.realism_items() == []  # CI's run stays as it was
    small = load_suite(REALISM, backends.names())
    assert [a.name for a in small.realism.axes] == [a.name for a in default.realism.axes]


@pytest.mark.parametrize(("realism", "changes", "expect"), [
    ({**BLUR, "scenario": "nope"}, {}, "suite.realism.scenario"),
    ({"axes": {}}, {}, "suite.realism.axes"),
    ({"axes": {"blur": [{"strength": "none", "image": {"blur_sigma_px": 1.0}}]}}, {},
     "suite.realism.axes.blur[0].strength"),
    ({"axes": {"blur": [{"strength": "x"}]}}, {}, "suite.realism.axes.blur[0]: give"),
    ({"axes": {"blur": [{"strength": "x", "image": {"blur_sigma_px": 30.0}}]}}, {},
     "suite.realism.axes.blur[0].image.blur_sigma_px"),
    ({"axes": {"jpeg": [{"strength": "x", "image": {"jpeg_quality": 0}}]}}, {},
     "suite.realism.axes.jpeg[0].image.jpeg_quality"),
    ({"axes": {"jpeg": [{"strength": "x", "image": {}}]}}, {},
     "suite.realism.axes.jpeg[0].image: changes nothing"),
    ({"axes": {"bayer": [{"strength": "x", "response": {"bayer": {"pattern": "XYZW"}}}]}}, {},
     "suite.realism.axes.bayer (x, seed 7)"),
    ({"axes": {"blur": [BLUR["axes"]["blur"][0], BLUR["axes"]["blur"][0]]}}, {},
     "two strengths are called '1px'"),
    ({**BLUR, "detectors": ["sift"]}, {}, "suite.realism.detectors"),
    (BLUR, {"quick": {"axes": ["nope"]}}, "suite.quick.axes"),
    (BLUR, {"quick": {"axes": ["blur"], "scenarios": ["lens-fisheye220"]}},
     "suite.quick.axes: the realism scenario"),
])
def test_a_bad_realism_table_is_one_line_naming_the_field(realism, changes, expect):
    with pytest.raises(SpecError) as err:  # SuiteError, or the spec's field readers' error
        parse_suite(with_realism(realism, **changes), backends.names())
    assert expect in str(err.value) and "\n" not in str(err.value)


def test_a_realism_dataset_named_like_a_scenarios_is_refused():
    data = with_realism({"axes": {"x": [{"strength": "y", "image": {"jpeg_quality": 50}}]}})
    data["scenarios"].append({"name": "base.x-y"})
    with pytest.raises(SuiteError, match="is a scenario's"):
        parse_suite(data, backends.names())


R10 = {"lens": {"aperture_radius": 0.01, "focus_distance": 0.25}}


def test_a_strength_at_another_spp_needs_its_reference_at_that_spp():
    """quick.toml renders at 4 spp: a defocus strength at 64 spp compared with that 'none'
    would mix the 16x lower path-tracing noise with the blur (the defocus rows of issue 24)."""
    alone = {"axes": {"defocus": [{"strength": "R10", "camera": R10,
                                   "render": {"spp": 64}}]}}
    with pytest.raises(SuiteError) as err:
        parse_suite(with_realism(alone), backends.names())
    assert "suite.realism.axes.defocus[0] (R10): renders at 64 spp, its scenario at 4" in \
        str(err.value) and "render = { spp = 64 }" in str(err.value)
    assert "\n" not in str(err.value)
    # a reference at another spp is not one
    wrong = {"axes": {"defocus": [{"strength": "pinhole", "render": {"spp": 32}},
                                  *alone["axes"]["defocus"]]}}
    with pytest.raises(SuiteError, match=r"defocus\[1\] \(R10\): renders at 64"):
        parse_suite(with_realism(wrong), backends.names())
    # with its pinhole at 64 spp the axis is consistent (the render-only strength is its own)
    good = {"axes": {"defocus": [{"strength": "pinhole", "render": {"spp": 64}},
                                 *alone["axes"]["defocus"]]}}
    suite = parse_suite(with_realism(good), backends.names())
    assert [i.name for i in suite.realism_items()] == ["base.defocus-pinhole-seed7",
                                                       "base.defocus-R10-seed7"]


def test_an_aperture_below_the_floor_is_known_to_the_suite():
    axes = {"axes": {"defocus": [{"strength": "low", "camera": R10},
                                 {"strength": "pinhole", "render": {"spp": APERTURE_SPP_FLOOR}},
                                 {"strength": "high", "camera": R10,
                                  "render": {"spp": APERTURE_SPP_FLOOR}}],
                     "vignetting": [{"strength": "cos4",
                                     "camera": {"lens": {"vignetting": "cos4"}}}]}}
    suite = parse_suite(with_realism(axes), backends.names())
    low, pinhole, high = suite.realism.axes[0].strengths
    assert suite.aperture_undersampled(low) == 4  # the scenario's spp
    assert suite.aperture_undersampled(pinhole) is None  # no aperture
    assert suite.aperture_undersampled(high) is None  # at the floor
    assert suite.aperture_undersampled(suite.realism.axes[1].strengths[0]) is None


def test_the_shipped_defocus_axes_render_the_aperture_at_the_floor_or_are_flagged():
    """realism.toml's defocus rows measure the blur: every aperture at APERTURE_SPP_FLOOR
    spp or more, beside a pinhole at that spp (the suite's reference check). default.toml's
    are at its 16 spp, which the leaderboard flags (tests/benchmark/test_benchmark.py)."""
    small = load_suite(REALISM, backends.names())
    (defocus,) = [a for a in small.realism.axes if a.name == "defocus"]
    apertures = [s for s in defocus.strengths if "camera" in s.overrides]
    assert len(apertures) == 2
    for strength in apertures:
        spec = small.strength_spec(strength)
        assert spec.camera_lens.has_aperture and spec.render.spp >= APERTURE_SPP_FLOOR
        assert small.aperture_undersampled(strength) is None
    assert any(set(s.overrides) == {"render"} and
               small.strength_spec(s).render.spp == APERTURE_SPP_FLOOR
               for s in defocus.strengths)
