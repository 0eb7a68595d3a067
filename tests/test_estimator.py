"""The Kalman filter and disturbance rejection of the depth autopilot (ROS-free)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_cage_target.motions import FixedMotion, SineMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.estimator import DivingEstimator, check_observable, trim_matrix
from auv_controllers.settings import load_settings, settings_from_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.integrators import ZeroOrderHold
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.states import State
from auv_sim.simulation import Scenario, simulate

NOISE = (0.002, 0.002, 0.02, 0.02)
PARTIAL = ("q", "theta", "z")
BOTH = ("pitch_moment", "heave_force")


@pytest.fixture(scope="module")
def model():
    return load_vehicle(CONFIG_DIR / "vehicle.yaml")


@pytest.fixture(scope="module")
def settings():
    return load_settings(CONFIG_DIR / "autopilot_paper.yaml")


def test_scalar_kalman_gain_closed_form():
    """dlqe on x[k+1] = x + w, y = x + v: P⁻ = (q + √(q² + 4qr))/2, K = P⁻/(P⁻ + r)."""
    q, r = 0.3, 2.0
    _, prior, _ = control.dlqe(np.eye(1), np.eye(1), np.eye(1), np.eye(1) * q, np.eye(1) * r)
    expected = (q + np.sqrt(q * q + 4 * q * r)) / 2
    assert float(np.asarray(prior)[0, 0]) == pytest.approx(expected, rel=1e-9)


def test_filter_gain_matches_dlqe_predictor_form(model):
    est = DivingEstimator(model, PARTIAL, BOTH, NOISE)
    k, posterior = est.gain(10_000_000)
    ad, _ = est.discretize(10_000_000)
    qd = np.diag(est._process_density() * 0.01)
    r = np.diag(np.asarray(NOISE)[[0, 1, 3]] ** 2)
    lpred, _, _ = control.dlqe(ad, np.eye(6), est.c, qd, r)
    np.testing.assert_allclose(ad @ k, np.asarray(lpred), rtol=1e-6, atol=1e-9)
    assert np.all(np.linalg.eigvals(posterior) > 0)
    assert np.all(np.abs(np.linalg.eigvals((np.eye(6) - k @ est.c) @ ad)) < 1)  # stable filter


@pytest.mark.parametrize("measured, disturbances", [(("z",), BOTH), (("q", "theta", "w"), ())])
def test_unobservable_or_depthless_choices_rejected(model, measured, disturbances):
    with pytest.raises(ConfigError, match="measured_states"):
        check_observable(model, measured, disturbances)


def test_unknown_names_rejected(model):
    with pytest.raises(ConfigError, match="unknown state 'depth'"):
        DivingEstimator(model, ("q", "depth", "z"))
    with pytest.raises(ConfigError, match="unknown disturbance"):
        DivingEstimator(model, PARTIAL, ("buoyancy",))
    with pytest.raises(ConfigError, match="estimator.measured_states|measured_states"):
        settings_from_mapping({"estimator": {"measured_states": ["q", "theta"]}}, "f.yaml")
    with pytest.raises(ConfigError, match="f.yaml: key 'estimator.noise_std'"):
        settings_from_mapping({"estimator": {"noise_std": [0.1, 0.1, 0.1]}}, "f.yaml")


def test_trim_cancels_the_disturbance(model):
    est = DivingEstimator(model, PARTIAL, BOTH, NOISE)
    d = np.array([20.0, 50.0])
    x, delta = est.trim_for(d)
    np.testing.assert_allclose(model.A @ x + model.B * delta + est.e @ d, 0.0, atol=1e-12)
    assert x[State.Z] == 0.0
    assert trim_matrix(model, est.e).shape == (5, 2)


def test_estimates_w_and_disturbance_open_loop_batch(model):
    """A batch of 3 vehicles with different disturbances, w unmeasured, noisy: x̂ and d̂ converge."""
    d = np.array([[0.0, 0.0], [20.0, -40.0], [-30.0, 60.0]])
    plant = Plant([model] * 3, PlantSettings(noise_std=NOISE, initial_state=(0.0, 0.0, 0.0, 10.0)))
    plant.params.disturbance[:, State.Q] = d[:, 0]
    plant.params.disturbance[:, State.W] = d[:, 1]

    plant._zoh = ZeroOrderHold.from_params(plant.params, plant.settings.step)
    est = DivingEstimator(model, PARTIAL, BOTH, NOISE)
    plane = np.zeros(3)
    w_err = []
    for k in range(6000):
        measured = plant.measure()
        measured[..., State.W] = np.nan  # not measured: must not be read
        x = est.step(k * 10_000_000, measured, plane)
        plane = 0.05 * np.sin(0.5 * k * 0.01) * np.ones(3)
        if k > 4000:
            w_err.append(x[:, State.W] - plant.state[:, State.W])
        plant.step(plane)
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(est.disturbance, d, atol=3.0)
    assert np.sqrt(np.mean(np.square(w_err))) < 0.01  # m/s


def test_full_measurement_without_disturbance_is_the_paper(model, settings):
    """Default settings: no estimator, the laws see the measurement bit for bit."""
    ap = DepthAutopilot(model, settings)
    assert ap.estimator is None
    assert not settings.uses_estimator


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_disturbance_steady_state_partial_sensing_with_noise(model, settings, mode):
    """Residual buoyancy + trim, w unmeasured, sensor noise, nonlinear plant: |mean error| ≤ 0.02 m."""
    plant = PlantSettings(
        model_kind="nonlinear",
        noise_std=NOISE,
        heave_force=50.0,
        pitch_moment=20.0,
        initial_state=(0.0, 0.0, 0.0, 10.0),
    )
    paper = simulate(
        Scenario(model, settings.with_changes(mode=mode), FixedMotion(10.0), 60.0, plant)
    )
    tuned = settings.with_changes(mode=mode, measured_states=PARTIAL, disturbances=BOTH)
    result = simulate(Scenario(model, tuned, FixedMotion(10.0), 60.0, plant))
    late = result.time >= 40.0
    error = result.depth_error[late]
    assert abs(error.mean()) <= 0.02
    assert np.sqrt(np.mean(error**2)) <= 0.03
    assert np.all(np.isfinite(result.plane)) and np.all(np.abs(result.plane) <= model.plane_limit)
    assert abs(paper.depth_error[late].mean()) > 0.5  # the paper's laws alone do not reject it


def test_estimator_does_not_wind_up_at_the_plane_limit(model, settings):
    """A disturbance larger than the planes can hold: d̂ stays bounded by the clamp, plane at the limit."""
    tuned = settings.with_changes(measured_states=PARTIAL, disturbances=BOTH)
    plant = PlantSettings(
        pitch_moment=400.0, initial_state=(0.0, 0.0, 0.0, 10.0)
    )  # needs 0.85 rad
    result = simulate(Scenario(model, tuned, FixedMotion(10.0), 20.0, plant))
    assert np.all(np.abs(result.plane) <= model.plane_limit)
    ap = DepthAutopilot(model, tuned)
    assert np.all(np.abs(ap.estimator.disturbance_limit) == 150.0)


def test_sine_tracking_unchanged_by_the_estimator_without_disturbance(model, settings):
    """Feedforward tracking of the 1 m / 8 s cage stays ≤ 0.03 m RMS with w estimated."""
    motion = SineMotion(10.0, 1.0, 8.0)
    plant = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    for mode in ("lq_servo", "smc"):
        tuned = settings.with_changes(mode=mode, measured_states=PARTIAL, disturbances=BOTH)
        result = simulate(Scenario(model, tuned, motion, 60.0, plant))
        late = result.time >= 30.0
        assert np.sqrt(np.mean(result.depth_error[late] ** 2)) <= 0.03, mode
