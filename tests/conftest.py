"""Shared fixtures: the Mitsuba variant, the shipped specs, small rendered datasets."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


@pytest.fixture(scope="session")
def mitsuba_llvm():
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    from omnisynth import render

    render.register()
    return mi


@pytest.fixture(scope="session")
def calib_spec():
    from omnisynth.render.spec import load_spec

    return load_spec(SCENES / "orifl190_calib.toml")


@pytest.fixture(scope="session")
def room_spec():
    from omnisynth.render.spec import load_spec

    return load_spec(SCENES / "room_views.toml")


def with_render(spec, **changes):
    return dataclasses.replace(spec, render=dataclasses.replace(spec.render, **changes))


@pytest.fixture(scope="session")
def room_dataset(tmp_path_factory, room_spec, mitsuba_llvm):
    """The room spec's three views at 4 spp, written by the dataset writer."""
    from omnisynth.render.dataset import write_dataset

    out = tmp_path_factory.mktemp("room")
    write_dataset(with_render(room_spec, spp=4), out)
    return out


@pytest.fixture(scope="session")
def calib8_dataset(tmp_path_factory, calib_spec, mitsuba_llvm):
    """The first 8 views of the calibration spec at 8 spp."""
    from omnisynth.render.dataset import write_dataset

    out = tmp_path_factory.mktemp("calib8")
    write_dataset(with_render(calib_spec, spp=8), out, frame_limit=8)
    return out


@pytest.fixture(scope="session")
def table3_dataset(tmp_path_factory, mitsuba_llvm):
    """scenes/table3.toml at 32 spp."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec

    out = tmp_path_factory.mktemp("table3")
    write_dataset(with_render(load_spec(SCENES / "table3.toml"), spp=32), out)
    return out


@pytest.fixture(scope="session")
def sequence5_dataset(tmp_path_factory, mitsuba_llvm):
    """The first 5 frames of scenes/room_sequence.toml at 160x120 and 1 spp: a sequence with
    timestamps and no target (as ``--frames 5 --spp 1 --resolution 160x120`` renders it)."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.overrides import Overrides, apply_overrides
    from omnisynth.render.spec import load_spec

    out = tmp_path_factory.mktemp("sequence5")
    spec = apply_overrides(load_spec(SCENES / "room_sequence.toml"),
                           Overrides(spp=1, resolution=(160, 120)))
    write_dataset(spec, out, frame_limit=5)
    return out
