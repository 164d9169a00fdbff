"""The thesis's models: parameters, thrust curve, linearization and the per-mode reduced models."""

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from fcd.errors import ParameterError
from fcd.models.linearization import linearize, thesis_matrices
from fcd.models.reduced import MODES, SAMPLE_TIME_S, all_reduced_models, reduced_model
from fcd.models.thrust import ThrustCurve
from fcd.models.vehicle import VehicleParameters

pytestmark = pytest.mark.unit

MODELS = ("newton-euler", "euler-lagrange")


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("frame", ["+", "X"])
def test_linearization_equals_the_thesis_matrices(model, frame):
    vehicle = VehicleParameters(frame=frame)
    a, b = thesis_matrices(vehicle)
    lin = linearize(vehicle, model)
    np.testing.assert_allclose(lin.a, a, atol=1e-8)
    np.testing.assert_allclose(lin.b, b, atol=1e-8)
    # The entries the thesis prints, by value.
    assert lin.a[1, 8] == pytest.approx(9.807)
    assert lin.a[3, 10] == pytest.approx(9.807)
    assert lin.b[5, 0] == pytest.approx(1 / 1.568)
    assert lin.b[11, 3] == pytest.approx(1 / 0.0135)


@pytest.mark.parametrize("model", MODELS)
def test_linearization_follows_the_parameters(model):
    vehicle = VehicleParameters(mass_kg=2.5, jxx_kgm2=0.02, jyy_kgm2=0.03, jzz_kgm2=0.05, gravity_mps2=9.78)
    a, b = thesis_matrices(vehicle)
    lin = linearize(vehicle, model)
    np.testing.assert_allclose(lin.a, a, atol=1e-8)
    np.testing.assert_allclose(lin.b, b, atol=1e-8)


def test_linearization_about_a_displaced_hover_is_the_same():
    vehicle = VehicleParameters()
    x_bar = np.zeros(12)
    x_bar[[0, 2, 4]] = (30.0, -12.0, 50.0)
    a, b = thesis_matrices(vehicle)
    np.testing.assert_allclose(linearize(vehicle, x_bar=x_bar).a, a, atol=1e-8)


@pytest.mark.parametrize("mode", list(MODES))
def test_reduced_models_are_controllable_and_observable(mode):
    m = reduced_model(mode)
    n = {"stabilize": 6, "althold": 8, "gnss": 12}[mode]
    assert m.n_states == n
    assert m.controllability_rank == n and m.observability_rank == n
    assert m.gramian_c_min_eig > 0 and m.gramian_o_min_eig > 0
    assert m.controllable and m.observable
    assert m.discrete.dt == SAMPLE_TIME_S
    # ZOH: A_d = expm(A T), B_d = integral of expm(A s) B ds.
    a, b = np.asarray(m.continuous.A), np.asarray(m.continuous.B)
    block = np.zeros((n + 4, n + 4))
    block[:n, :n], block[:n, n:] = a * SAMPLE_TIME_S, b * SAMPLE_TIME_S
    e = scipy.linalg.expm(block)
    np.testing.assert_allclose(m.discrete.A, e[:n, :n], atol=1e-12)
    np.testing.assert_allclose(m.discrete.B, e[:n, n:], atol=1e-12)


def test_reduced_models_are_cut_from_eq_4_31_4_36_4_40():
    models = all_reduced_models()
    stab = models["stabilize"]
    assert stab.state_names == ("psi", "dpsi", "theta", "dtheta", "phi", "dphi")
    assert stab.output_names == ("psi", "theta", "phi")
    b = np.asarray(stab.continuous.B)
    assert np.all(b[:, 0] == 0)  # stabilize has no thrust authority (eq. 4.31)
    assert b[1, 1] == pytest.approx(1 / 0.0336) and b[3, 2] == pytest.approx(1 / 0.0124)
    assert models["althold"].output_names == ("z", "psi", "theta", "phi")
    c = np.asarray(models["gnss"].continuous.C)
    expected = np.zeros((6, 12))
    for row, col in enumerate((0, 2, 4, 6, 8, 10)):
        expected[row, col] = 1
    np.testing.assert_array_equal(c, expected)  # eq. 4.40


def test_an_uncontrollable_variant_is_reported_so():
    # A model that loses its yaw input must not pass the check.
    m = reduced_model("stabilize")
    b = np.asarray(m.continuous.B).copy()
    b[:, 1] = 0
    import control

    assert np.linalg.matrix_rank(control.ctrb(np.asarray(m.continuous.A), b)) < 6


@pytest.mark.parametrize("name, value", [
    ("mass_kg", 0.0), ("mass_kg", -1.568), ("mass_kg", math.nan), ("mass_kg", math.inf), ("mass_kg", 1568.0),
    ("jxx_kgm2", 0.0), ("jyy_kgm2", -0.01), ("jzz_kgm2", math.nan), ("arm_length_m", 0.0),
    ("arm_length_m", 24.4), ("yaw_torque_constant_m", -0.021), ("gravity_mps2", 0.0),
])
def test_bad_physical_parameters_name_themselves(name, value):
    with pytest.raises(ParameterError) as err:
        VehicleParameters(**{name: value})
    assert err.value.name == name
    assert name in str(err.value) and "allowed" in str(err.value)


def test_bad_frame_and_override_names_are_refused():
    with pytest.raises(ParameterError, match="frame"):
        VehicleParameters(frame="H")
    with pytest.raises(ParameterError, match="mass"):
        VehicleParameters().with_overrides({"mass": 1.0})
    with pytest.raises(ParameterError, match="thrust.q"):
        VehicleParameters().with_overrides({"thrust": {"q": 1.0}})
    # A thrust that is not a ThrustCurve (nor a mapping of its fields) is refused, not used.
    with pytest.raises(ParameterError, match=r"^thrust = \(5\.441e-05, 0\.01586, 0\.014808\) .* a ThrustCurve$"):
        VehicleParameters(thrust=(5.441e-5, 0.01586, 0.014808))
    with pytest.raises(ParameterError, match=r"^thrust = 3\.0 .* a ThrustCurve$"):
        VehicleParameters().with_overrides({"thrust": 3.0})
    heavier = VehicleParameters().with_overrides({"mass_kg": 2.0, "thrust": {"b_n": 0.017}})
    assert heavier.mass_kg == 2.0 and heavier.thrust.b_n == 0.017


def test_a_vehicle_its_motors_cannot_lift_is_refused():
    with pytest.raises(ParameterError, match="thrust"):
        VehicleParameters(mass_kg=4.0)


@pytest.mark.parametrize("kwargs", [
    {"a_n": -1e-3},            # falls before 255
    {"b_n": -0.02},            # falls at 0
    {"a_n": math.nan},
    {"c_n": -8.0},             # no lift even at 255
])
def test_thrust_curve_must_be_monotonic_and_finite(kwargs):
    with pytest.raises(ParameterError):
        ThrustCurve(**kwargs)


def test_thrust_curve_matches_eq_3_5_and_saturates():
    curve = ThrustCurve()
    assert curve.force_n(100) == pytest.approx(5.441e-5 * 100**2 + 0.01586 * 100 + 0.014808)
    assert curve.force_n(0) == 0.0 and curve.force_n(-5) == 0.0
    assert curve.force_n(300) == curve.force_n(255) == curve.max_force_n
    assert curve.command_fit(100.0) == 255.0 and curve.command_fit(-1.0) == 0.0


@given(st.floats(min_value=0.5, max_value=255.0))
def test_exact_inverse_round_trips(command):
    curve = ThrustCurve()
    assert curve.command_exact(curve.force_n(command)) == pytest.approx(command, abs=1e-9)


def test_eq_3_5_and_3_6_agree_over_the_hover_range():
    """The thesis's two independent fits agree within 3 % of thrust around hover.

    Hover needs m g / 4 = 3.84 N per motor; the range checked is 60 % to 140 % of it.
    """
    curve = ThrustCurve()
    hover = VehicleParameters().hover_thrust_n / 4
    forces = np.linspace(0.6 * hover, 1.4 * hover, 81)
    errors = [abs(curve.force_n(curve.command_fit(f)) - f) / f for f in forces]
    assert max(errors) < 0.03
    # ...and the command they imply differs by less than 4 counts of 255.
    assert max(abs(curve.command_fit(f) - curve.command_exact(f)) for f in forces) < 4.0


@settings(max_examples=30)
@given(st.floats(min_value=0.5, max_value=3.0), st.floats(min_value=0.005, max_value=0.1))
def test_reduced_models_stay_controllable_for_any_valid_vehicle(mass, inertia):
    vehicle = VehicleParameters(mass_kg=mass, jxx_kgm2=inertia, jyy_kgm2=inertia, jzz_kgm2=2 * inertia)
    for mode in MODES:
        m = reduced_model(mode, vehicle)
        assert m.controllable and m.observable


def test_a_vehicle_file_overrides_the_thesis_values(tmp_path):
    from fcd.models.vehicle import load_vehicle

    path = tmp_path / "v.toml"
    path.write_text('[vehicle]\nmass_kg = 1.7\nframe = "+"\n[vehicle.thrust]\nb_n = 0.0162\n')
    vehicle = load_vehicle(str(path))
    assert (vehicle.mass_kg, vehicle.frame, vehicle.thrust.b_n) == (1.7, "+", 0.0162)
    assert vehicle.jxx_kgm2 == 0.0135


@pytest.mark.parametrize("text, key", [
    ("[vehicle]\nmass_kg = -1.0\n", "vehicle.mass_kg"),
    ("[vehicle]\nmass_kg = \"heavy\"\n", "vehicle.mass_kg"),
    ("[vehicle]\nmas_kg = 1.0\n", "vehicle.mas_kg"),
    ("[vehicle.thrust]\na_n = -1.0\n", "vehicle.thrust"),
    ("[vehicle.thrust]\nb_n = true\n", "vehicle.thrust.b_n"),
    ("[vehicel]\nmass_kg = 1.0\n", "vehicel"),
    ("[vehicle\nmass_kg = 1.0\n", "vehicle file"),
])
def test_a_bad_vehicle_file_names_the_key(tmp_path, text, key):
    from fcd.models.vehicle import load_vehicle

    path = tmp_path / "v.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as err:
        load_vehicle(str(path))
    assert str(err.value).startswith(key)


@pytest.mark.parametrize("make, match", [
    (lambda d: d / "missing.toml", r"^vehicle file = '.*missing\.toml' .* a readable file \(No such file"),
    (lambda d: d, r"^vehicle file = .* a readable file \(Is a directory\)"),
    # Latin-1 "e acute" in a comment: tomllib would raise UnicodeDecodeError, not a ParameterError.
    (lambda d: _write_bytes(d / "latin1.toml", b"[vehicle]\nmass_kg = 1.7  # pes\xe9\n"),
     r"^vehicle file = '.*latin1\.toml' .* UTF-8 text \(byte 0xe9 at offset 30 is not\)$"),
    (lambda d: _write_bytes(d / "table.toml", b"[vehicle]\nthrust = 3.0\n"),
     r"^vehicle\.thrust = 3\.0 .* a table of thrust-curve coefficients$"),
    (lambda d: _write_bytes(d / "value.toml", b"vehicle = 3\n"), r"^vehicle = 3 .* a \[vehicle\] table$"),
])
def test_an_unreadable_or_misshapen_vehicle_file_is_a_parameter_error(tmp_path, make, match):
    from fcd.models.vehicle import load_vehicle

    with pytest.raises(ParameterError, match=match):
        load_vehicle(str(make(tmp_path)))


def _write_bytes(path, data: bytes):
    path.write_bytes(data)
    return path
