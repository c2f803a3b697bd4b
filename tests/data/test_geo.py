import numpy as np
import pytest

from adapt.data.geo import latlon_to_utm, utm_zone


def test_reference_point_of_the_utm_package():
    east, north, zone = latlon_to_utm(51.2, 7.5)
    assert zone == 32
    assert east == pytest.approx(395201.3104, abs=0.01)
    assert north == pytest.approx(5673135.2412, abs=0.01)


def test_equator_on_central_meridian_and_southern_hemisphere():
    east, north, zone = latlon_to_utm(0.0, 3.0)
    assert (zone, float(east), float(north)) == (31, 500000.0, 0.0)
    east, north, zone = latlon_to_utm(-27.4777, 153.0284)  # Gardens Point, Brisbane
    assert zone == 56 and 6.9e6 < north < 7.0e6 and 4.9e5 < east < 5.1e5


def test_metric_distances_along_a_street():
    # 0.001 degree of latitude is about 110.6 m
    east, north, _ = latlon_to_utm(np.array([-27.0, -27.001]), np.array([153.0, 153.0]))
    assert np.hypot(np.diff(east), np.diff(north))[0] == pytest.approx(110.7, abs=0.5)


def test_norway_exception():
    assert utm_zone(60.0, 5.0) == 32
