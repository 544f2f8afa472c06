"""Handle encoders: the handler where the geometry says, calibration offsets removed, bad readings refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from milo.geometry import GO2, handle_to_handler_body
from milo.perception.errors import PerceptionInputError
from milo.perception.handle import HandleCalibration, estimate_handler, handler_disc
from milo.perception.types import HandleReading


def reading(az: float, el: float = 0.5, length: float = 1.0) -> HandleReading:
    return HandleReading(azimuth_rad=az, elevation_rad=el, length_m=length, stamp_s=1.0)


@pytest.mark.parametrize("az", [-math.pi + 0.4, math.pi - 0.9, math.pi])
def test_handler_matches_the_geometry_and_has_a_height(az):
    est = estimate_handler(reading(az))
    np.testing.assert_allclose(est.xy_body_m, handle_to_handler_body(az, 0.5, 1.0))
    assert est.tip_body_m[2] == pytest.approx(GO2.handle_mount_height_m + math.sin(0.5))
    assert handler_disc(est).tolist() == [[*est.xy_body_m, GO2.handler_radius_m]]


def test_calibration_offsets_are_removed():
    cal = HandleCalibration(azimuth_zero_rad=0.2, elevation_zero_rad=-0.1)
    est = estimate_handler(reading(-math.pi + 0.6 + 0.2, 0.5 - 0.1), cal)
    np.testing.assert_allclose(est.xy_body_m, handle_to_handler_body(-math.pi + 0.6, 0.5, 1.0))


@pytest.mark.parametrize(("r", "match"), [
    (reading(0.1), "points forward"),
    (reading(math.pi, el=1.6), "elevation"),
    (reading(math.pi, length=1.5), "length 1.500 m"),
    (reading(float("nan")), "not finite"),
])
def test_out_of_range_readings_are_refused(r, match):
    with pytest.raises(PerceptionInputError, match=match):
        estimate_handler(r)
