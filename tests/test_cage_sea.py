"""The cage's sea-state physics without ROS: spectra, ship RAOs, tether, synthesis, parameters, CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from conftest import CONFIG_DIR
from scipy.signal import welch

from auv_bringup.cli import main
from auv_cage_target.motions import (
    DEFAULTS,
    PARAMETERS,
    FixedMotion,
    ReplayMotion,
    SineMotion,
    StepMotion,
    make_motion,
    sea_conditions,
)
from auv_cage_target.sea_state import SeaConditions, SeaStateMotion, heave_statistics
from auv_cage_target.ship import BoxHull, heave_pitch_rao, tip_heave_rao
from auv_cage_target.spectrum import (
    SEA_STATES,
    encounter_frequency,
    jonswap,
    jonswap_normalisation,
    orbital_decay,
    pierson_moskowitz,
)
from auv_cage_target.tether import Tether
from auv_dynamics.errors import ConfigError

G = 9.81


# ----------------------------------------------------------------------------- spectra
@pytest.mark.parametrize("sea_state", sorted(SEA_STATES))
def test_ittc_spectrum_has_hs_and_peak_of_its_sea_state(sea_state):
    hs, t0 = SEA_STATES[sea_state]
    omega = np.linspace(0.01, 20.0, 200001)
    s = pierson_moskowitz(omega, hs, t0)
    m0 = np.trapezoid(s, omega)
    assert 4.0 * math.sqrt(m0) == pytest.approx(hs, rel=2e-3)
    # closed form of the peak: dS/dω = 0 at ω⁴ = 4B/5, B = 1949/T0⁴  →  ωp ≈ 2π/T0
    assert omega[np.argmax(s)] == pytest.approx((4.0 * 1949.0 / 5.0) ** 0.25 / t0, abs=1e-3)
    assert omega[np.argmax(s)] == pytest.approx(2.0 * math.pi / t0, rel=2e-3)
    # spot value against the formula typed out: A = 487 Hs²/T0⁴, B = 1949/T0⁴
    w = 0.8
    expected = 487.0 * hs**2 / t0**4 * w**-5 * math.exp(-1949.0 / t0**4 * w**-4)
    assert float(pierson_moskowitz(w, hs, t0)) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("gamma", [2.0, 3.3, 5.0])
def test_jonswap_keeps_hs_and_matches_dnv_normalisation(gamma):
    hs, t0 = 1.88, 8.8
    omega = np.linspace(0.01, 20.0, 200001)
    s = jonswap(omega, hs, t0, gamma)
    assert 4.0 * math.sqrt(np.trapezoid(s, omega)) == pytest.approx(hs, rel=2e-3)
    # DNV-RP-C205 §3.5.5: A_γ = 1 − 0.287 ln γ approximates our numerical normalisation
    assert 1.0 / jonswap_normalisation(gamma) == pytest.approx(
        1.0 - 0.287 * math.log(gamma), rel=5e-3
    )
    # at the peak the JONSWAP is γ·A_γ times the ITTC
    wp = 2.0 * math.pi / t0
    assert float(jonswap(wp, hs, t0, gamma) / pierson_moskowitz(wp, hs, t0)) == pytest.approx(
        gamma / jonswap_normalisation(gamma), rel=1e-9
    )


@pytest.mark.parametrize("kind", ["ittc", "jonswap"])
def test_synthesised_elevation_has_the_spectrum_by_welch(kind):
    """Welch PSD of the synthesised elevation vs S(ω), where S ≥ 25 % of its peak: within 10 %."""
    conditions = SeaConditions(1.88, 8.8, spectrum=kind, gamma=3.3)
    fs = 2.0
    t = np.arange(0.0, 8 * 3600.0, 1.0 / fs)
    estimates = []
    for seed in (11, 12, 13):  # three independent 8-hour records, averaged
        motion = SeaStateMotion(10.0, conditions, components=400, seed=seed)
        f, p = welch(motion.elevation(t), fs=fs, nperseg=512)
        estimates.append(p)
    omega = 2.0 * np.pi * f
    measured = np.mean(estimates, axis=0) / (2.0 * np.pi)  # m²/Hz → m²·s/rad
    expected = conditions.wave_density(omega)
    band = expected >= 0.25 * expected.max()
    assert band.sum() >= 8
    error = np.abs(measured[band] / expected[band] - 1.0)
    assert error.max() < 0.10, f"max spectral error {error.max():.3f}"


@pytest.mark.parametrize("sea_state,kind", [(2, "ittc"), (4, "ittc"), (5, "ittc"), (4, "jonswap")])
def test_four_std_of_long_series_is_hs(sea_state, kind):
    hs, t0 = SEA_STATES[sea_state]
    motion = SeaStateMotion(
        10.0, SeaConditions(hs, t0, spectrum=kind), components=300, seed=sea_state
    )
    z = motion.elevation(np.arange(0.0, 3 * 3600.0, 0.5))
    assert 4.0 * np.std(z) == pytest.approx(hs, rel=0.05)
    assert 4.0 * np.std(z) == pytest.approx(4.0 * math.sqrt(motion.wave_variance()), rel=0.01)


# ----------------------------------------------------------------------------- ship
def _jensen_by_hand(omega: float, speed: float) -> tuple[float, float]:
    """Jensen, Mansour & Olsen (2004) for L=75, B=17, T=6, Cb=0.7, head seas, step by step."""
    length, beam, draft, cb = 75.0, 17.0, 6.0, 0.7
    k = omega**2 / G
    alpha = 1.0 + speed / math.sqrt(G * length) * math.sqrt(k * length)  # cos β = −1
    bc = beam * cb
    a = 2.0 * math.sin(k * alpha**2 * bc / 2.0) * math.exp(-k * alpha**2 * draft)
    kappa = math.exp(-k * draft)
    f = math.sqrt((1.0 - k * draft) ** 2 + (a**2 / (k * bc * alpha**3)) ** 2)
    eta = 1.0 / math.sqrt(
        (1.0 - 2.0 * k * draft * alpha**2) ** 2 + (a**2 / (k * bc * alpha**2)) ** 2
    )
    u = k * length / 2.0
    heave = eta * kappa * f * math.sin(u) / u
    pitch = eta * kappa * f * 24.0 / ((k * length) ** 2 * length) * (math.sin(u) - u * math.cos(u))
    return heave, pitch


@pytest.mark.parametrize("speed,heave,pitch", [(0.0, 0.75819, 0.032118), (4.0, 1.02954, 0.043613)])
def test_rao_reproduces_the_hand_checked_case(speed, heave, pitch):
    # hand values at ω = 0.6 rad/s: k = 0.036697, u = kL/2 = 1.37615, sin(u)/u = 0.70835, κ = 0.80237;
    # U = 0: A = 0.34762, f = 0.82745, η = 1.60178 → |H3| = 0.75819, |H5| = 0.032118 rad/m
    h3, h5 = heave_pitch_rao(0.6, BoxHull(75.0, 17.0, 6.0, 0.7), speed, math.pi)
    by_hand = _jensen_by_hand(0.6, speed)
    assert abs(complex(h3)) == pytest.approx(by_hand[0], rel=1e-12)
    assert abs(complex(h5)) == pytest.approx(by_hand[1], rel=1e-12)
    assert abs(complex(h3)) == pytest.approx(heave, rel=1e-4)
    assert abs(complex(h5)) == pytest.approx(pitch, rel=1e-4)


def test_long_waves_the_ship_and_the_tip_follow_the_surface():
    """Long waves: H3 → 1, H5 → i k cos β (ξ5 = −∂ζ/∂x), tip heave → ζ at the tip."""
    hull = BoxHull()
    omega = 0.15  # λ = 2740 m
    k = omega**2 / G
    for heading in (math.pi, math.radians(135.0), 0.3):
        h3, h5 = heave_pitch_rao(omega, hull, 0.0, heading)
        assert complex(h3) == pytest.approx(1.0, abs=0.01)
        assert complex(h5) == pytest.approx(1j * k * math.cos(heading), rel=0.01)
        x = -33.0
        wave_at_tip = np.exp(-1j * k * x * math.cos(heading))  # ζ ∝ exp(i(ωt − k x cos β))
        assert abs(complex(tip_heave_rao(omega, hull, 0.0, heading, x)) - wave_at_tip) < 0.01


def test_tip_heave_is_heave_minus_lever_arm_times_pitch():
    omega = np.linspace(0.3, 1.5, 7)
    h3, h5 = heave_pitch_rao(omega, BoxHull(), 2.0, math.pi)
    np.testing.assert_allclose(
        tip_heave_rao(omega, BoxHull(), 2.0, math.pi, -30.0), h3 + 30.0 * h5
    )
    # at a stern A-frame the pitch adds to the heave near the peak of SS4
    assert abs(complex(tip_heave_rao(0.7, BoxHull(), 0.0, math.pi, -33.75))) > 1.5 * abs(
        complex(heave_pitch_rao(0.7, BoxHull())[0])
    )


def test_encounter_frequency():
    assert float(encounter_frequency(0.6, 5.0, math.pi)) == pytest.approx(0.6 + 0.36 * 5.0 / G)
    assert float(encounter_frequency(0.6, 5.0, 0.0)) == pytest.approx(0.6 - 0.36 * 5.0 / G)
    assert float(encounter_frequency(0.6, 5.0, math.pi / 2)) == pytest.approx(0.6)
    assert float(encounter_frequency(3.0, 5.0, 0.0)) == pytest.approx(abs(3.0 - 9.0 * 5.0 / G))


# ----------------------------------------------------------------------------- tether
def test_short_stiff_tether_transmits_the_full_heave():
    # base-excitation transmissibility (Den Hartog): |Tr| = √(1+(2ζr)²)/√((1−r²)²+(2ζr)²), r = ω/ωn
    omega = np.linspace(0.2, 2.0, 50)
    deviations = []
    for length, ea in ((100.0, 3.0e7), (10.0, 3.0e7), (1.0, 3.0e8)):
        tether = Tether(length=length, axial_stiffness=ea, cage_mass=2000.0, damping_ratio=0.05)
        wn = math.sqrt(ea / length / 3000.0)
        assert tether.natural_frequency == pytest.approx(wn)
        r = omega / wn
        closed = np.sqrt(1 + (0.1 * r) ** 2) / np.sqrt((1 - r**2) ** 2 + (0.1 * r) ** 2)
        np.testing.assert_allclose(np.abs(tether.transmissibility(omega)), closed, rtol=1e-12)
        deviations.append(np.max(np.abs(tether.transmissibility(omega) - 1.0)))
    assert deviations[0] > 0.03  # 100 m: 4 % at 2 rad/s
    assert deviations[1] < 5e-3  # the default 10 m cable
    assert deviations[2] < 5e-5  # → 1 as EA/L grows


def test_soft_tether_resonates_with_the_closed_form_peak():
    # |Tr(ωn)| = √(1 + (2ζ)²)/(2ζ)
    tether = Tether(
        length=2000.0,
        axial_stiffness=1.0e6,
        cage_mass=2000.0,
        added_mass_coefficient=0.5,
        damping_ratio=0.1,
    )
    wn = math.sqrt(1.0e6 / 2000.0 / 3000.0)
    assert tether.natural_frequency == pytest.approx(wn)
    assert abs(complex(tether.transmissibility(wn))) == pytest.approx(math.sqrt(1 + 0.04) / 0.2)
    assert abs(complex(tether.transmissibility(10.0 * wn))) < 0.05


# ----------------------------------------------------------------------------- synthesis
def test_cage_depth_sign_ship_heave_up_makes_the_cage_shallower():
    motion = make_motion({"motion": "sea_state", "depth": 30.0, "seed": 5}, "test")
    t = np.arange(0.0, 600.0, 0.25)
    tip_up = motion.tip_heave(t)
    depth = np.asarray(motion.sample(t).depth)
    np.testing.assert_allclose(depth, 30.0 - tip_up, atol=5e-3 * np.std(tip_up))
    assert np.corrcoef(depth, tip_up)[0, 1] < -0.999
    # in very long waves the tip rides the surface: depth − 30 ≈ −ζ
    long_sea = SeaStateMotion(30.0, SeaConditions(1.0, 30.0), components=200, seed=1)
    corr = np.corrcoef(np.asarray(long_sea.sample(t).depth), long_sea.elevation(t))[0, 1]
    assert corr < -0.95


def test_rate_and_acceleration_are_the_derivatives_of_depth():
    motion = make_motion({"motion": "sea_state", "sea_state": 5, "seed": 2}, "test")
    t = np.linspace(100.0, 160.0, 601)
    h = 1e-3
    plus, minus, mid = motion.sample(t + h), motion.sample(t - h), motion.sample(t)
    rate_fd = (plus.depth - minus.depth) / (2 * h)
    accel_fd = (plus.depth - 2 * mid.depth + minus.depth) / h**2
    scale = np.std(mid.heave_rate)
    assert np.max(np.abs(rate_fd - mid.heave_rate)) < 1e-5 * scale
    assert np.max(np.abs(accel_fd - mid.heave_acceleration)) < 1e-3 * np.std(
        mid.heave_acceleration
    )


def test_seeded_reproducibility():
    params = {"motion": "sea_state", "sea_state": 4, "seed": 42}
    t = np.arange(0.0, 300.0, 0.1)
    first = make_motion(params, "test").sample(t)
    again = make_motion(dict(params), "test").sample(t)
    other = make_motion(dict(params, seed=43), "test").sample(t)
    np.testing.assert_array_equal(first.depth, again.depth)
    np.testing.assert_array_equal(first.heave_rate, again.heave_rate)
    np.testing.assert_array_equal(first.heave_acceleration, again.heave_acceleration)
    assert np.max(np.abs(first.depth - other.depth)) > 0.2
    assert abs(np.corrcoef(first.depth, other.depth)[0, 1]) < 0.5
    # the scalar path of the node gives the array path's numbers
    motion = make_motion(params, "test")
    for time in (0.0, 12.34, 1.7e9 + 0.01):
        scalar = motion.sample(time)
        vector = motion.sample(np.array([time]))
        assert scalar.depth == pytest.approx(float(vector.depth[0]), abs=1e-12)
        assert scalar.heave_rate == pytest.approx(float(vector.heave_rate[0]), abs=1e-12)


def test_series_is_not_periodic():
    motion = make_motion({"motion": "sea_state"}, "test")  # 300 components over [0.6, 4]·ωp
    period = 2.0 * math.pi / motion.bin_width  # repeat time of an unjittered comb
    t = np.arange(0.0, 200.0, 0.25)
    first, later = motion.sample(t).depth, motion.sample(t + period).depth
    assert np.max(np.abs(first - later)) > 0.3


def test_cage_keeps_ship_heave_at_depth_while_orbital_motion_decays():
    assert float(orbital_decay(2 * math.pi / 8.8, 10.0)) == pytest.approx(
        math.exp(-((2 * math.pi / 8.8) ** 2) / G * 10.0)
    )
    t = np.arange(0.0, 1800.0, 0.5)
    shallow = make_motion({"motion": "sea_state", "depth": 10.0, "tether_length": 10.0}, "test")
    deep = make_motion({"motion": "sea_state", "depth": 100.0, "tether_length": 100.0}, "test")
    std_shallow, std_deep = np.std(shallow.sample(t).depth), np.std(deep.sample(t).depth)
    assert std_deep == pytest.approx(std_shallow, rel=0.01)
    orbital_10, orbital_100 = (
        np.std(shallow.orbital_heave(t, 10.0)),
        np.std(shallow.orbital_heave(t, 100.0)),
    )
    assert orbital_10 < 0.75 * np.std(shallow.elevation(t))
    assert orbital_100 < 0.05 * orbital_10


def test_spectral_statistics_agree_with_the_series():
    conditions = sea_conditions({"motion": "sea_state", "sea_state": 4}, "test")
    stats = heave_statistics(conditions)
    motion = SeaStateMotion(0.0, conditions, 300, seed=9)
    t = np.arange(0.0, 3 * 3600.0, 0.5)
    heave = -np.asarray(motion.sample(t).depth)
    assert 4.0 * np.std(heave) == pytest.approx(stats.significant_heave, rel=0.05)
    ups = np.count_nonzero((heave[:-1] < 0) & (heave[1:] >= 0))
    assert t[-1] / ups == pytest.approx(stats.zero_crossing_period, rel=0.05)
    # the default stern A-frame of the 75 m ship in head seas: the ship's pitch times the
    # 33.75 m lever arm adds to its heave, about the wave's own std Hs/4 = 0.47 m at SS4
    assert 0.3 < stats.heave_std < 0.7
    assert 6.0 < stats.mean_period < 11.0


# ----------------------------------------------------------------------------- parameters
def test_make_motion_builds_each_motion():
    assert make_motion({"motion": "fixed", "depth": 5.0}, "t") == FixedMotion(5.0)
    assert make_motion(
        {"motion": "step", "depth": 5.0, "step_size": 2.0, "step_time": 3.0}, "t"
    ) == StepMotion(5.0, 2.0, 3.0)
    assert make_motion(
        {"motion": "sine", "depth": 5, "heave_amplitude": 1, "heave_period": 4}, "t"
    ) == SineMotion(5.0, 1.0, 4.0)
    given = make_motion(
        {
            "motion": "sea_state",
            "sea_state": 0,
            "significant_wave_height": 2.5,
            "modal_period": 11.0,
        },
        "t",
    )
    assert (given.conditions.significant_wave_height, given.conditions.modal_period) == (2.5, 11.0)
    table = make_motion({"motion": "sea_state", "sea_state": 3}, "t")
    assert (table.conditions.significant_wave_height, table.conditions.modal_period) == (0.88, 7.5)
    assert table.conditions.wave_heading == pytest.approx(math.pi)


@pytest.mark.parametrize(
    "params,key,fragment",
    [
        ({"heave_period": -1.0}, "heave_period", "> 0"),
        ({"heave_period": 0.0}, "heave_period", "> 0"),
        ({"motion": "wobble"}, "motion", "one of"),
        ({"sea_state": 1}, "sea_state", "one of"),
        ({"sea_state": 4.0}, "sea_state", "integer"),
        ({"spectrum": "bretschneider"}, "spectrum", "one of"),
        ({"gamma": 0.5}, "gamma", ">= 1"),
        ({"depth": float("nan")}, "depth", "finite"),
        ({"depth": "deep"}, "depth", "number"),
        ({"depth": True}, "depth", "number"),
        ({"tether_length": 0.0}, "tether_length", "> 0"),
        ({"cage_mass": -5.0}, "cage_mass", "> 0"),
        ({"seed": -1}, "seed", "[0,"),
        ({"n_components": 3}, "n_components", "[16,"),
        ({"modal_period": 1.0}, "modal_period", ">= 2"),
        ({"lever_arm": -100.0}, "lever_arm", "beyond the ship"),
        ({"ship_draft": 20.0, "ship_beam": 10.0}, "ship_draft", "less than ship_beam"),
        ({"motion": "replay"}, "replay_file", "needs a CSV"),
        (
            {"motion": "replay", "replay_file": "/nonexistent/cage.csv"},
            "replay_file",
            "cannot read",
        ),
        ({"publish_rate_hz": 0.0}, "publish_rate_hz", "> 0"),
    ],
)
def test_bad_parameters_are_rejected_with_the_reason(params, key, fragment):
    with pytest.raises(ConfigError) as info:
        make_motion(params, "cage.yaml")
    assert info.value.source == "cage.yaml"
    assert info.value.key == key
    assert fragment in info.value.problem


def test_config_file_holds_every_parameter_with_its_typed_default():
    data = yaml.safe_load((CONFIG_DIR / "cage.yaml").read_text())
    params = data["cage_target"]["ros__parameters"]
    assert list(params) == [spec.name for spec in PARAMETERS]
    for name, value in params.items():
        assert type(value) is type(DEFAULTS[name]), name
        assert value == DEFAULTS[name], name
    assert make_motion(params, "config/cage.yaml") == SineMotion(10.0, 1.0, 8.0)


# ----------------------------------------------------------------------------- replay
def test_replay_interpolates_with_consistent_derivatives(tmp_path):
    t = np.linspace(0.0, 20.0, 41)
    depth = 10.0 + 0.05 * t**2 - 0.002 * t**3  # a cubic: the not-a-knot spline is exact
    path = tmp_path / "record.csv"
    path.write_text(
        "time,depth\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), depth.tolist()))
    )
    motion = make_motion({"motion": "replay", "replay_file": str(path)}, "test")
    assert isinstance(motion, ReplayMotion)
    tq = np.array([0.3, 7.77, 19.9])
    s = motion.sample(tq)
    np.testing.assert_allclose(s.depth, 10.0 + 0.05 * tq**2 - 0.002 * tq**3, atol=1e-9)
    np.testing.assert_allclose(s.heave_rate, 0.1 * tq - 0.006 * tq**2, atol=1e-9)
    np.testing.assert_allclose(s.heave_acceleration, 0.1 - 0.012 * tq, atol=1e-8)
    before, after = motion.sample(-5.0), motion.sample(25.0)
    assert (before.depth, before.heave_rate, before.heave_acceleration) == (10.0, 0.0, 0.0)
    assert after.depth == pytest.approx(depth[-1])
    assert (after.heave_rate, after.heave_acceleration) == (0.0, 0.0)


@pytest.mark.parametrize(
    "text,fragment",
    [
        ("0,10\n1,11\n1,12\n", "increase strictly"),
        ("0,10\nx,11\n", "line 2"),
        ("0,10\n", "at least 2"),
        ("speed,heading\n1,2\n2,3\n", "names no time"),
    ],
)
def test_bad_replay_files_are_rejected(tmp_path, text, fragment):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        make_motion({"motion": "replay", "replay_file": str(path)}, "test")
    assert info.value.key == "replay_file"
    assert fragment in info.value.problem


# ----------------------------------------------------------------------------- auv cage
def test_auv_cage_writes_csv_and_png_that_replay(tmp_path):
    out = tmp_path / "out"
    code = main(
        [
            "cage",
            "--sea-state",
            "4",
            "--duration",
            "60",
            "--seed",
            "7",
            "--rate",
            "20",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    data = np.loadtxt(out / "cage_heave.csv", delimiter=",", skiprows=1)
    header = (out / "cage_heave.csv").read_text().splitlines()[0]
    assert header == "time_s,depth_m,heave_rate_mps,heave_accel_mps2"
    assert data.shape == (1201, 4)
    expected = make_motion({"motion": "sea_state", "sea_state": 4, "seed": 7}, "t").sample(
        data[:, 0]
    )
    np.testing.assert_allclose(data[:, 1], expected.depth, rtol=1e-8)
    np.testing.assert_allclose(data[:, 2], expected.heave_rate, rtol=1e-6, atol=1e-9)
    assert (out / "cage_heave.png").stat().st_size > 10_000
    replay = make_motion({"motion": "replay", "replay_file": str(out / "cage_heave.csv")}, "t")
    np.testing.assert_allclose(replay.sample(data[:, 0]).depth, data[:, 1], atol=1e-8)
    assert main(["cage", "--heave-period", "-1", "--out", str(out)]) == 2
