"""Behaviour of fcd.geodesy: projections to local metres and the barometric formula (eq. 4.46)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod

from fcd.errors import ParameterError
from fcd.geodesy import (
    MAGNA_SIRGAS_AGREEMENT_PER_M,
    PROJECTION_NAMES,
    STANDARD_SEA_LEVEL_PRESSURE_HPA,
    THESIS_HOME,
    HomeLocation,
    Projection,
    altitude_from_pressure_m,
    make_projection,
    pressure_from_altitude_hpa,
)

pytestmark = pytest.mark.unit

WGS84 = Geod(ellps="WGS84")
lats = st.floats(-90.0, 90.0, allow_nan=False)
lons = st.floats(-180.0, 180.0, allow_nan=False)
offsets_m = st.floats(-5000.0, 5000.0, allow_nan=False)


def test_default_home_is_the_thesis_field_in_cali():
    home = HomeLocation()
    assert home == THESIS_HOME
    assert (home.lat_deg, home.lon_deg, home.alt_amsl_m) == (3.3752, -76.5335, 980.0)


@pytest.mark.parametrize("field, kwargs", [
    ("lat_deg", {"lat_deg": 90.5}),
    ("lat_deg", {"lat_deg": math.nan}),
    ("lon_deg", {"lon_deg": -180.5}),
    ("alt_amsl_m", {"alt_amsl_m": math.inf}),
    ("alt_amsl_m", {"alt_amsl_m": math.nan}),
])
def test_invalid_home_names_the_parameter(field, kwargs):
    with pytest.raises(ParameterError) as err:
        HomeLocation(**kwargs)
    assert err.value.name == field


def test_unknown_projection_lists_the_valid_names():
    with pytest.raises(ParameterError) as err:
        make_projection("utm", THESIS_HOME)
    assert err.value.name == "projection"
    for name in PROJECTION_NAMES:
        assert name in str(err.value)


@pytest.mark.parametrize("name", PROJECTION_NAMES)
def test_projections_by_name_put_home_at_the_origin(name):
    proj = make_projection(name, THESIS_HOME)
    assert isinstance(proj, Projection) and proj.name == name
    x, y, z = proj.to_local(THESIS_HOME.lat_deg, THESIS_HOME.lon_deg, THESIS_HOME.alt_amsl_m)
    assert abs(x) < 1e-6 and abs(y) < 1e-6 and abs(z) < 1e-6


@settings(max_examples=150, deadline=None)
@given(lat=lats, lon=lons, alt=st.floats(-400.0, 5000.0), x=offsets_m, y=offsets_m, z=st.floats(-200.0, 2000.0))
def test_local_round_trip_is_below_a_millimetre_anywhere(lat, lon, alt, x, y, z):
    proj = make_projection("local", HomeLocation(lat, lon, alt))
    back = proj.to_local(*proj.to_geodetic(x, y, z))
    assert math.dist(back, (x, y, z)) < 1e-3


@settings(max_examples=100, deadline=None)
@given(lat=st.floats(-89.0, 89.0), lon=lons, dlat=st.floats(-0.02, 0.02), dlon=st.floats(-0.02, 0.02))
def test_local_round_trip_from_geodetic(lat, lon, dlat, dlon):
    proj = make_projection("local", HomeLocation(lat, lon, 100.0))
    point = (lat + dlat, lon + dlon, 150.0)
    local = proj.to_local(*point)
    assert math.dist(proj.to_local(*proj.to_geodetic(*local)), local) < 1e-3


def test_a_point_100_m_north_of_home_is_y_100_m():
    home = HomeLocation(THESIS_HOME.lat_deg, THESIS_HOME.lon_deg, 0.0)
    lon, lat, _ = WGS84.fwd(home.lon_deg, home.lat_deg, 0.0, 100.0)  # geodesic, azimuth 0
    x, y, z = make_projection("local", home).to_local(lat, lon, 0.0)
    assert abs(x) < 1e-6
    assert y == pytest.approx(100.0, abs=1e-3)
    assert -2e-3 < z < 0.0  # the ellipsoid falls below the tangent plane by d^2 / 2R = 0.8 mm

    # At home's 980 m the same geodesic is 980 m further from the centre: 1.5e-4 longer.
    x, y, _ = make_projection("local", THESIS_HOME).to_local(lat, lon, THESIS_HOME.alt_amsl_m)
    assert y == pytest.approx(100.0, abs=0.05)


def test_magna_sirgas_agrees_with_the_local_plane_near_cali():
    local = make_projection("local", THESIS_HOME)
    magna = make_projection("magna-sirgas", THESIS_HOME)
    for distance_m in (50.0, 300.0, 500.0):
        for azimuth_deg in range(0, 360, 30):
            a = math.radians(azimuth_deg)
            x, y = distance_m * math.sin(a), distance_m * math.cos(a)
            lat, lon, alt = local.to_geodetic(x, y, 25.0)
            mx, my, mz = magna.to_local(lat, lon, alt)
            assert math.hypot(mx - x, my - y) < MAGNA_SIRGAS_AGREEMENT_PER_M * distance_m
            # Heights differ by the tangent plane's rise above the ellipsoid, d^2 / 2R.
            assert mz == pytest.approx(25.0, abs=distance_m ** 2 / (2 * 6.37e6) + 1e-3)
            assert math.dist(magna.to_local(*magna.to_geodetic(mx, my, mz)), (mx, my, mz)) < 1e-3


def test_magna_sirgas_refuses_a_home_outside_its_zone():
    with pytest.raises(ParameterError) as err:
        make_projection("magna-sirgas", HomeLocation(48.85, 2.35, 35.0))
    assert err.value.name == "home"


def test_eq_4_46_values():
    assert altitude_from_pressure_m(STANDARD_SEA_LEVEL_PRESSURE_HPA) == 0.0
    # The ISA gives 898.75 hPa at 1000 m; eq. 4.46's rounded constants agree to a metre.
    assert altitude_from_pressure_m(898.75) == pytest.approx(1000.0, abs=1.0)
    assert pressure_from_altitude_hpa(0.0, 1000.0) == 1000.0


@settings(max_examples=200, deadline=None)
@given(alt=st.floats(-500.0, 9000.0), p0=st.floats(900.0, 1100.0))
def test_eq_4_46_and_its_inverse_round_trip(alt, p0):
    p = pressure_from_altitude_hpa(alt, p0)
    assert altitude_from_pressure_m(p, p0) == pytest.approx(alt, abs=1e-6)
    assert pressure_from_altitude_hpa(altitude_from_pressure_m(p, p0), p0) == pytest.approx(p, rel=1e-12)


@pytest.mark.parametrize("call, name", [
    (lambda: altitude_from_pressure_m(0.0), "pressure_hpa"),
    (lambda: altitude_from_pressure_m(900.0, -1.0), "p0_hpa"),
    (lambda: pressure_from_altitude_hpa(50000.0), "alt_m"),
    (lambda: pressure_from_altitude_hpa(math.nan), "alt_m"),
])
def test_barometric_helpers_reject_bad_input(call, name):
    with pytest.raises(ParameterError) as err:
        call()
    assert err.value.name == name
