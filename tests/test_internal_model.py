"""The internal-model resonator (auv_controllers/internal_model.py), offline, no ROS.

Robustness claim checked here: with the vehicle profile (estimator trusting the model,
internal model tuned to the heave period it estimates from the cage, docs/vehicle.md, "Internal
model, heave-period estimate and authority governor"), a nonlinear truth with the nine hydrodynamic entries and M_δ ±20 % tracks a cage
motion within the plane's authority (0.5 m / 8 s) within 2× of the nominal RMS error
(LQ servo; SMC within 2.5×) on two independent sets of corners plus the worst corners of
the full 1024-corner sweep; beyond the plane's authority the internal model drops out
instead of limit-cycling; a sea-state cage never engages it.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from corners import SHORT_OF_AUTHORITY, sign_truth

import auv_controllers.autopilot as autopilot_module
from auv_cage_target.motions import SineMotion, make_motion
from auv_controllers.autopilot import RESONATOR_PLANE_SHARE, DepthAutopilot
from auv_controllers.internal_model import design_resonator, resonator_matrix
from auv_controllers.settings import load_settings, settings_from_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_sim.simulation import Scenario, run_loop, simulate

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
PROFILE = load_settings(CONFIG_DIR / "autopilot.yaml")
NOISE = (0.002, 0.002, 0.02, 0.02)
VARIANT = PROFILE.with_changes(internal_model_auto=False, internal_model_period=8.0)
"""The vehicle profile with the resonator at a fixed 8 s period."""
PLAIN = PROFILE.with_changes(internal_model_auto=False, internal_model_period=0.0)
"""The vehicle profile without the internal model."""
SWEEP_WORST = (
    [1, -1, -1, -1, 1, 1, 1, -1, 1, -1],
    [1, 1, -1, -1, 1, 1, 1, -1, 1, -1],
    [1, 1, -1, 1, 1, -1, 1, -1, 1, -1],
    [-1, -1, -1, -1, 1, -1, 1, -1, 1, -1],
)
"""Sign patterns (nine entries, then M_δ) of the worst corners of the 2^10-corner sweep."""


def corner_truths(seed: int):
    rng = np.random.default_rng(seed)
    n = len(HYDRODYNAMIC_ENTRIES)
    factors = [np.full(n, 1.2), np.full(n, 0.8)] + [
        1 + 0.2 * rng.choice([-1, 1], n) for _ in range(6)
    ]
    inputs = [0.8, 1.2] + list(1 + 0.2 * rng.choice([-1, 1], 6))
    return [MODEL.scaled(f, input_factor=i) for f, i in zip(factors, inputs)]


def settled_rms(
    settings,
    truths,
    amplitude=0.5,
    period=8.0,
    noise=NOISE,
    kind="nonlinear",
    duration=80.0,
    settle=40.0,
):
    plant = PlantSettings(model_kind=kind, noise_std=noise, initial_state=(0.0, 0.0, 0.0, 10.0))
    result = simulate(
        Scenario(
            MODEL,
            settings,
            SineMotion(10.0, amplitude, period),
            duration,
            plant=plant,
            truth=truths,
        )
    )
    assert (
        np.all(np.isfinite(result.plane))
        and np.abs(result.plane).max() <= MODEL.plane_limit + 1e-12
    )
    selected = result.time >= settle
    return np.sqrt(np.mean(result.depth_error[selected] ** 2, axis=0))


def test_resonator_has_its_poles_at_the_period_and_the_augmented_loop_is_stable():
    a_r = resonator_matrix(8.0, 0.05)
    poles = np.linalg.eigvals(a_r)
    omega = 2 * np.pi / 8.0
    np.testing.assert_allclose(np.abs(poles), omega, rtol=1e-12)  # natural frequency ω
    np.testing.assert_allclose(-poles.real / np.abs(poles), 0.05, rtol=1e-12)  # damping ζ_r
    design = design_resonator(MODEL, 400.0, 8.0, 0.05, 30.0)
    assert np.all(design.closed_loop_poles.real < 0)


def test_off_in_the_paper_design_auto_in_the_vehicle_profile():
    paper = load_settings(CONFIG_DIR / "autopilot_paper.yaml")
    assert paper.internal_model_period == 0.0 and not paper.uses_internal_model
    assert DepthAutopilot(MODEL, paper).resonator is None
    assert PROFILE.internal_model_auto
    assert DepthAutopilot(MODEL, PROFILE).resonator is None  # until the cage showed its period


@pytest.mark.parametrize("mode", ["lq_servo", "smc"])
def test_resonator_removes_the_model_error_at_the_cage_period(mode):
    """Linear truth, no noise: the error left by the inverse's model error drops ≥ 4× with the resonator."""
    truths = [MODEL, *corner_truths(0)[2:5]]
    without = settled_rms(
        VARIANT.with_changes(mode=mode, internal_model_period=0.0),
        truths,
        noise=(0.0,) * 4,
        kind="linear",
    )
    with_resonator = settled_rms(
        VARIANT.with_changes(mode=mode), truths, noise=(0.0,) * 4, kind="linear"
    )
    print(f"{mode}: without {np.round(without, 4)}, with {np.round(with_resonator, 4)}")
    hurt = without[1:] > 2 * without[0]  # corners whose model error shows in the tracking
    assert hurt.sum() >= 2
    assert np.all(with_resonator[1:][hurt] < 0.25 * without[1:][hurt])
    # nominal: e_z is taken against the cage, so the reference chain's own lag goes too
    assert with_resonator[0] < 0.5 * without[0]


CORNERS = [MODEL, *corner_truths(0), *corner_truths(1), *map(sign_truth, SWEEP_WORST)]
"""The nominal vehicle, two independent sets of ±20 % corners and the sweep's worst corners."""


@pytest.mark.parametrize("mode, ratio", [("lq_servo", 2.0), ("smc", 2.5)])
def test_the_resonator_keeps_corners_within_twice_the_nominal_error(mode, ratio):
    """The resonator at the cage's period from the start (the auto period's value, proved
    below): RMS over 40–80 s. The shipped profile, which first identifies the period, is the
    240 s sweep below (``make bench``)."""
    rms = settled_rms(VARIANT.with_changes(mode=mode), CORNERS)
    nominal, worst = rms[0], rms[1:].max()
    print(f"{mode}: nominal {nominal:.4f} m, worst {worst:.4f} m ({worst / nominal:.2f}x)")
    assert nominal < 0.005
    assert worst <= ratio * nominal
    plain = settled_rms(PLAIN.with_changes(mode=mode), CORNERS[1:])
    assert np.median(plain) > 2 * np.median(rms[1:])  # what the internal model buys


@pytest.mark.slow
@pytest.mark.parametrize("mode, ratio", [("lq_servo", 2.0), ("smc", 2.5)])
def test_within_twice_the_nominal_error_under_twenty_percent_model_error(mode, ratio):
    """The profile as shipped (period auto): period known at 70 s, engaged by 80 s, settled
    by ~160 s (RMS over 160–240 s)."""
    truths = CORNERS
    rms = settled_rms(PROFILE.with_changes(mode=mode), truths, duration=240.0, settle=160.0)
    nominal, worst = rms[0], rms[1:].max()
    print(
        f"{mode}: nominal {nominal:.4f} m, median {np.median(rms[1:]):.4f} m, worst {worst:.4f} m "
        f"({worst / nominal:.2f}x)"
    )
    assert nominal < 0.005
    assert worst <= ratio * nominal
    plain = settled_rms(PLAIN.with_changes(mode=mode), truths[1:], duration=240.0, settle=160.0)
    assert np.median(plain) > 2 * np.median(rms[1:])  # what the internal model buys


def test_the_period_is_estimated_from_the_cage():
    autopilot = DepthAutopilot(MODEL, PROFILE)

    run_loop(
        Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))),
        autopilot,
        SineMotion(10.0, 0.5, 7.3),
        100.0,
    )
    assert autopilot.heave_period == pytest.approx(7.3, rel=1e-3)
    assert autopilot.resonator is not None and autopilot.resonator.design.period == pytest.approx(
        7.3, rel=2e-3
    )
    assert float(autopilot.internal_model_level) == 1.0


@pytest.mark.parametrize(
    "mode, settings, duration",
    [
        ("lq_servo", "fixed period", 120.0),
        ("smc", "fixed period", 120.0),
        pytest.param("lq_servo", "shipped", 240.0, marks=pytest.mark.slow),
        pytest.param("smc", "shipped", 240.0, marks=pytest.mark.slow),
    ],
)
def test_beyond_the_planes_authority_the_internal_model_stands_aside(mode, settings, duration):
    """1 m / 8 s on corners that need 0.40–0.47 rad of plane for it (limit 0.4): the
    governor holds the reference back and the internal model stands aside, so the profile
    does as well as without it (the fixed-period resonator alone, without these guards:
    1.1 m RMS LQ limit cycle). RMS over the second half; the shipped profile (period auto)
    over 240 s runs in ``make bench``."""

    truths = [sign_truth(s) for s in SHORT_OF_AUTHORITY]
    design = PROFILE if settings == "shipped" else VARIANT
    with_model = settled_rms(
        design.with_changes(mode=mode),
        truths,
        amplitude=1.0,
        duration=duration,
        settle=duration / 2,
    )
    plain = settled_rms(
        PLAIN.with_changes(mode=mode),
        truths,
        amplitude=1.0,
        duration=duration,
        settle=duration / 2,
    )
    print(
        f"{mode}: profile {np.round(with_model, 4)}, without internal model {np.round(plain, 4)}"
    )
    assert np.all(with_model < 1.25 * plain + 0.005)
    assert with_model.max() < 0.15


def test_a_sea_state_cage_does_not_engage_it():
    motion = make_motion({"motion": "sea_state", "depth": 10.0, "sea_state": 4, "seed": 3}, "test")
    plant = PlantSettings(
        model_kind="nonlinear", noise_std=NOISE, initial_state=(0.0, 0.0, 0.0, 10.0)
    )
    auto = simulate(Scenario(MODEL, PROFILE, motion, 240.0, plant=plant))
    plain = simulate(Scenario(MODEL, PLAIN, motion, 240.0, plant=plant))
    np.testing.assert_array_equal(auto.plane, plain.plane)


@pytest.mark.parametrize("share", [RESONATOR_PLANE_SHARE, 0.01])
def test_resonator_action_is_capped(monkeypatch, share):
    """A truth with 20 % less plane authority on a 1.5 m / 8 s cage: |K_ξ·ξ| ≤ share × plane limit.

    With the shipped share (0.25) the resonator needs ~0.008 rad here; with 0.01 (0.004 rad)
    the cap is what bounds it.
    """

    monkeypatch.setattr(autopilot_module, "RESONATOR_PLANE_SHARE", share)
    autopilot = DepthAutopilot(MODEL, VARIANT)
    plant_settings = PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0))
    truth = corner_truths(0)[0]  # every entry +20 %, M_delta −20 %

    class Probe:
        def start(self, *args):
            self.action = []

        def record(self, k, state, measured, out):
            self.action.append(abs(float(autopilot.resonator.feedback())))

        def finish(self):
            return np.array(self.action)

    action = run_loop(
        Plant(truth, plant_settings), autopilot, SineMotion(10.0, 1.5, 8.0), 60.0, recorder=Probe()
    )
    cap = share * MODEL.plane_limit
    assert action.max() <= cap * (1 + 1e-9)
    if share < 0.02:
        assert action.max() > 0.9 * cap  # the cap is what bounds it here


@pytest.mark.parametrize(
    "text, key",
    [
        ("internal_model:\n  period: -1\n", "internal_model.period"),
        ("internal_model:\n  damping: 1.5\n", "internal_model.damping"),
        ("internal_model:\n  weight: 0\n", "internal_model.weight"),
        ("internal_model:\n  frequency: 1\n", "internal_model.frequency"),
        ("internal_model:\n  period: often\n", "internal_model.period"),
    ],
)
def test_bad_internal_model_values_name_the_key(text, key):
    with pytest.raises(ConfigError) as info:
        settings_from_mapping(yaml.safe_load(text), "design.yaml")
    assert key in str(info.value) and "design.yaml" in str(info.value)
