"""validate/metrics/model_fields.py: parameters and errors of recovered cameras of any model."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.render.cameras import ORIFL190, KannalaBrandtCamera, PinholeRadtan8Camera
from omnisynth.validate.metrics.model_fields import (
    camera_fields,
    centre_and_slope,
    has_xi,
    parameter_errors,
    project_points,
)


def test_the_unified_centre_and_slope_are_u0_v0_and_f_over_one_plus_xi():
    centre, slope = centre_and_slope(ORIFL190)
    assert np.allclose(centre, [ORIFL190.u0, ORIFL190.v0], atol=1e-12)
    # one-sided difference over 1e-3 rad: relative error O(delta^2) = 1e-6
    assert slope == pytest.approx([ORIFL190.fu / (1 + ORIFL190.xi),
                                   ORIFL190.fv / (1 + ORIFL190.xi)], rel=1e-5)


def test_errors_of_the_truth_itself_are_zero_and_xi_only_for_the_unified_model():
    errors = parameter_errors(ORIFL190, ORIFL190)
    assert all(v == 0.0 for v in errors.values()) and "xi" in errors
    kb = KannalaBrandtCamera(640, 480, 223.0, 222.0, 327.37, 231.87, 0.0, 0.0, 0.0, 0.0)
    errors = parameter_errors(kb, ORIFL190)
    assert "xi" not in errors and not has_xi(kb)
    assert errors["u0"] == pytest.approx(0.0, abs=1e-9)
    assert errors["v0"] == pytest.approx(0.0, abs=1e-9)
    true_slope = ORIFL190.fu / (1 + ORIFL190.xi)  # 222.3 px/rad along x
    assert errors["centre_slope_relative"] == pytest.approx(
        np.mean([223.0 / true_slope, 222.0 / (ORIFL190.fv / (1 + ORIFL190.xi))]) - 1, abs=1e-5)


def test_fields_name_the_model_and_its_parameters():
    assert camera_fields(ORIFL190)["model"] == "omnidir" and camera_fields(ORIFL190)["xi"] == 2.916
    cam = PinholeRadtan8Camera(640, 480, 300.0, 300.0, 320.0, 240.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0,
                               0.0, 0.0)
    fields = camera_fields(cam)
    assert fields["model"] == "pinhole_radtan8" and fields["k1"] == 0.1 and "xi" not in fields
    with pytest.raises(TypeError):
        camera_fields(object())


def test_points_are_projected_in_one_call_and_split_back():
    a = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]])
    b = np.array([[0.0, 0.2, 1.0]])
    out = project_points(ORIFL190, [a, b])
    assert [len(o) for o in out] == [2, 1]
    assert np.allclose(out[1], ORIFL190.project(b)[0])
