"""render/spec_lens.py: a camera table's ``lens`` sub-table, its defaults and bad inputs."""

from __future__ import annotations

import pytest

from omnisynth.render.lens import Lens
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_lens import parse_lens


def test_no_lens_is_the_default():
    assert parse_lens({"fx": 1.0}) == Lens() and Lens().trivial
    assert parse_lens({"lens": {}}) == Lens()


def test_every_field():
    lens = parse_lens({"lens": {"vignetting": [-0.2, 0.01], "aperture_radius": 0.002,
                                "focus_distance": 1.5, "psf_sigma": [0.4, 1]}})
    assert lens == Lens(vignetting="polynomial", vignetting_coefficients=(-0.2, 0.01),
                        aperture_radius=0.002, focus_distance=1.5, psf_sigma=(0.4, 1.0))
    assert parse_lens({"lens": {"vignetting": "cos4"}}).has_vignetting
    assert not parse_lens({"lens": {"vignetting": "none", "aperture_radius": 0}}).has_aperture


@pytest.mark.parametrize("lens, field", [
    ([1], "camera.lens: expected a table"),
    ({"vignette": "cos4"}, "unknown key(s) 'vignette'"),
    ({"vignetting": "cos3"}, "camera.lens.vignetting: must be"),
    ({"vignetting": []}, "camera.lens.vignetting: must be a list of 1 to 8"),
    ({"vignetting": [0.1] * 9}, "camera.lens.vignetting: must be a list of 1 to 8"),
    ({"vignetting": [0.1, "x"]}, "camera.lens.vignetting[1]: must be a number"),
    ({"vignetting": [1e9]}, "camera.lens.vignetting[0]: must be a number in"),
    ({"aperture_radius": -0.001, "focus_distance": 1}, "camera.lens.aperture_radius"),
    ({"aperture_radius": 0.2, "focus_distance": 1}, "camera.lens.aperture_radius"),
    ({"aperture_radius": 0.001}, "camera.lens.focus_distance: required"),
    ({"aperture_radius": 0.001, "focus_distance": 0}, "camera.lens.focus_distance: must be"),
    ({"focus_distance": 2.0}, "camera.lens.focus_distance: only with aperture_radius > 0"),
    ({"psf_sigma": [-0.5]}, "camera.lens.psf_sigma[0]: must be a number in [0.0, 20.0]"),
    ({"psf_sigma": [True]}, "camera.lens.psf_sigma[0]"),
])
def test_bad_inputs_are_one_line(lens, field):
    with pytest.raises(SpecError) as info:
        parse_lens({"lens": lens})
    assert field in str(info.value) and "\n" not in str(info.value)


def test_where_names_a_rig_camera():
    with pytest.raises(SpecError, match=r"cameras\[1\]\.lens\.aperture_radius"):
        parse_lens({"lens": {"aperture_radius": "1"}}, "cameras[1]")
