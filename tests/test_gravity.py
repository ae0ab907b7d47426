import doctest

import pytest

from fieldcal import gravity
from fieldcal.errors import InputError


def test_docstring_examples():
    assert doctest.testmod(gravity).failed == 0


@pytest.mark.parametrize("latitude, expected", [(0.0, 9.7803253359), (90.0, 9.8321849378)])
def test_wgs84_normal_gravity_at_equator_and_pole(latitude, expected):
    assert gravity.normal_gravity(latitude) == pytest.approx(expected, abs=1e-9)


def test_free_air_gradient_is_about_3_086e_6_per_metre():
    drop = gravity.normal_gravity(45.0) - gravity.normal_gravity(45.0, 100.0)
    assert drop / 100.0 == pytest.approx(3.086e-6, rel=2e-3)


@pytest.mark.parametrize("latitude, altitude", [(91.0, 0.0), (0.0, 1e6)])
def test_impossible_places_are_refused(latitude, altitude):
    with pytest.raises(InputError):
        gravity.normal_gravity(latitude, altitude)
