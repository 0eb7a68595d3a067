"""Vehicle model, derivatives and integrators against the paper and against scipy."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from scipy.integrate import solve_ivp

from auv_dynamics.dynamics import DivingParams, linear_derivative, nonlinear_derivative
from auv_dynamics.einsum import einsum
from auv_dynamics.errors import ConfigError
from auv_dynamics.integrators import ZeroOrderHold, rk4_step
from auv_dynamics.model import load_vehicle, vehicle_from_mapping
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.states import State

VEHICLE = CONFIG_DIR / "vehicle.yaml"


@pytest.fixture(scope="module")
def model():
    return load_vehicle(VEHICLE)


def test_open_loop_poles_match_the_paper(model):
    poles = np.sort(np.linalg.eigvals(model.A).real)
    paper = np.sort([0.0, -0.0214, -1.3879, -15.8077])
    assert abs(poles[-1]) < 1e-9
    np.testing.assert_allclose(poles[:-1], paper[:-1], rtol=5e-3)


def test_physical_coefficients_give_the_same_matrices(model):
    coefficients = {
        "m": 24.8805 + 10.0,
        "Iyy": 721.9688 + 5.0,
        "M_qdot": 5.0,
        "M_wdot": -25.1773,
        "Z_qdot": -25.1773,
        "Z_wdot": 10.0,
        "M_q": -761.2897,
        "M_w": 254.8579,
        "Z_q": -348.9493 - 5.0 * (24.8805 + 10.0),
        "Z_w": -390.297,
        "restoring_moment": -20.8333,
        "M_delta": -472.6,
    }
    physical = vehicle_from_mapping({"forward_speed": 5.0, "coefficients": coefficients}, "test")
    np.testing.assert_allclose(physical.mass_matrix, model.mass_matrix, atol=1e-9)
    np.testing.assert_allclose(physical.system_matrix, model.system_matrix, atol=1e-9)
    np.testing.assert_allclose(physical.input_matrix, model.input_matrix, atol=1e-12)


def test_positive_plane_pitches_the_nose_the_way_m_delta_says(model):
    """M_δ < 0: a positive plane gives a nose-down moment, so θ goes negative and depth grows."""
    assert model.input_matrix[State.Q] < 0
    params = DivingParams.from_models(model)
    xdot = linear_derivative(0.0, np.zeros(4), 0.1, params)
    assert xdot[State.Q] < 0  # nose-down pitch acceleration
    zoh = ZeroOrderHold.from_params(params, 0.01)
    x = np.zeros(4)
    for _ in range(300):
        x = zoh.advance(x, 0.1)
    assert x[State.THETA] < -0.01
    assert x[State.Z] > 0.1  # deeper: depth positive down


def test_nose_down_at_forward_speed_increases_depth(model):
    params = DivingParams.from_models(model)
    x = np.zeros(4)
    x[State.THETA] = -0.1  # nose down
    xdot = linear_derivative(0.0, x, 0.0, params)
    assert xdot[State.Z] == pytest.approx(model.forward_speed * 0.1)
    xdot_nl = nonlinear_derivative(0.0, x, 0.0, params)
    assert xdot_nl[State.Z] == pytest.approx(model.forward_speed * np.sin(0.1))


def test_zoh_matches_solve_ivp(model):
    params = DivingParams.from_models(model, heave_force=3.0, pitch_moment=-2.0)
    step = 0.01
    zoh = ZeroOrderHold.from_params(params, step)
    x = np.array([0.05, -0.02, 0.1, 3.0])
    plane = lambda k: 0.2 * np.sin(0.3 * k)  # noqa: E731 - a held input sequence
    x_zoh = x.copy()
    x_ivp = x.copy()
    for k in range(200):
        x_zoh = zoh.advance(x_zoh, plane(k))
        sol = solve_ivp(
            lambda t, y, u=plane(k): linear_derivative(t, y, u, params),
            (0.0, step),
            x_ivp,
            rtol=1e-12,
            atol=1e-12,
            method="DOP853",
        )
        x_ivp = sol.y[:, -1]
    np.testing.assert_allclose(x_zoh, x_ivp, atol=1e-6)


def test_nonlinear_rk4_matches_solve_ivp(model):
    params = DivingParams.from_models(model)
    x0 = np.array([0.0, 0.5, 0.2, 0.0])  # large pitch: the sin/cos terms matter
    x = x0.copy()
    for k in range(100):
        x = rk4_step(nonlinear_derivative, k * 0.01, x, 0.05, params, 0.01)
    sol = solve_ivp(
        lambda t, y: nonlinear_derivative(t, y, 0.05, params),
        (0.0, 1.0),
        x0,
        rtol=1e-11,
        atol=1e-12,
    )
    np.testing.assert_allclose(x, sol.y[:, -1], atol=1e-6)
    x_lin = solve_ivp(
        lambda t, y: linear_derivative(t, y, 0.05, params), (0.0, 1.0), x0, rtol=1e-11
    ).y[:, -1]
    assert abs(x_lin[State.Z] - x[State.Z]) > 1e-3  # and the nonlinear terms are really there


def test_plant_respects_plane_angle_and_rate_limits(model):
    plant = Plant(model, PlantSettings())
    planes = []
    for k in range(300):
        plant.step(5.0 if k < 150 else -5.0)
        planes.append(float(plant.plane))
    planes = np.array(planes)
    assert np.abs(planes).max() <= model.plane_limit + 1e-12
    assert np.abs(np.diff(planes)).max() <= model.plane_rate_limit * 0.01 + 1e-12
    assert planes.max() == pytest.approx(model.plane_limit)


def test_noise_is_seeded_and_per_run(model):
    settings = PlantSettings(noise_std=(0.01, 0.01, 0.01, 0.1), noise_seed=4)
    a = [Plant(model, settings).measure() for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])
    batch = Plant([model, model, model], settings)
    single = Plant(model, PlantSettings(noise_std=settings.noise_std, noise_seed=4, run_index=2))
    for _ in range(1500):  # across a chunk boundary
        np.testing.assert_array_equal(batch.measure()[2], single.measure())
    assert (
        np.std(np.array([Plant(model, settings).measure() for _ in range(1)])[..., State.Z]) >= 0.0
    )


def test_step_einsum_gives_a_batch_row_the_single_vehicle_result_bit_for_bit():
    """The reason the step code uses einsum: row i of a batch product equals the product of
    vehicle i alone, exactly, for C-ordered and row-sliced batches (BLAS's gemv/gemm do not
    promise it; a Fortran-ordered batch is summed in another order, so the step code keeps C order)."""
    rng = np.random.default_rng(7)
    matrix, weights = rng.standard_normal((4, 4)), rng.standard_normal(4)
    per_run = rng.standard_normal((500, 4, 4))
    for vectors in (rng.standard_normal((500, 4)), rng.standard_normal((500, 6))[:, :4]):
        batches = (
            ("...j,ij->...i", lambda v, i: (v, matrix)),
            ("...j,j->...", lambda v, i: (v, weights)),
            ("...ij,...j->...i", lambda v, i: (per_run if i is None else per_run[i], v)),
        )
        for subscripts, operands in batches:
            batch = einsum(subscripts, *operands(vectors, None))
            for i in (0, 17, 499):
                single = einsum(subscripts, *operands(np.array(vectors[i]), i))
                np.testing.assert_array_equal(batch[i], single)
    np.testing.assert_allclose(
        einsum("...j,ij->...i", vectors, matrix), vectors @ matrix.T, rtol=1e-12, atol=1e-12
    )


def _write(tmp_path, data, name="vehicle.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _base():
    return yaml.safe_load(VEHICLE.read_text())


@pytest.mark.parametrize(
    "edit, key, words",
    [
        (lambda d: d.pop("mass_matrix"), "mass_matrix", "missing"),
        (lambda d: d.update(system_matrix=[[1.0, 2.0]]), "system_matrix", "shape"),
        (lambda d: d.update(input_matrix=[float("nan"), 0.0, 0.0, 0.0]), "input_matrix", "finite"),
        (
            lambda d: d.update(
                mass_matrix=[[1.0, 0, 0, 0], [0, 1.0, 0, 0], [2.0, 0, 0, 0], [0, 0, 0, 1.0]]
            ),
            "mass_matrix",
            "singular",
        ),
        (
            lambda d: d.update(input_matrix=[0.0, 0.0, 0.0, 0.0]),
            "input_matrix",
            "not controllable",
        ),
        (lambda d: d.update(forward_speed=-1.0), "forward_speed", "> 0"),
        (lambda d: d.update(plane_limit="big"), "plane_limit", "number"),
    ],
)
def test_bad_vehicle_files_name_file_key_and_problem(tmp_path, edit, key, words):
    data = _base()
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert str(path) in message and f"'{key}'" in message and words in message


def test_unreadable_and_non_mapping_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_vehicle(tmp_path / "absent.yaml")
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_vehicle(path)
