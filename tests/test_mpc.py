"""mode: mpc offline (no ROS): the bound it is held to, its targets, fallbacks and bumpless switches.

The bound (issue 18's table) is computed by :mod:`auv_controllers.bound` with SLSQP, two ways
(piecewise-linear planes with exact limits and exact cost; truncated Fourier series with the
limits at samples): independent of the MPC (OSQP, receding horizon, time domain).
The MPC runs the offline simulation (the node's step code) with the default design (estimator,
w not measured, disturbance estimate) and the project's own cage (100 Hz, on time); RMS over
two whole periods from 30 s (the full 30–90 s figures are in ``benchmarks/run.py --only mpc``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CONFIG_DIR
from foreign_cage import ForeignSampler, RecordedHeave
from graphutil import rms_window
from scipy import signal
from test_cage_predictor import closed_loop as sampled_closed_loop

from auv_bringup.cli import main as cli_main
from auv_bringup.references import parse_reference
from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.bound import fourier_bound, periodic_bound, record_bound
from auv_controllers.mpc import MpcSettings, PlaneGainEstimator, PlanePlanner
from auv_controllers.settings import MODES, load_settings, settings_from_mapping
from auv_dynamics.errors import ConfigError
from auv_dynamics.model import HYDRODYNAMIC_ENTRIES, load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_sim.simulation import HistoryRecorder, ModeSwitch, run_loop

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")
SETTINGS = load_settings(CONFIG_DIR / "autopilot.yaml").with_changes(
    mpc=MpcSettings(time_limit=0.0)
)
"""The default design; no solve time limit, so that the runs do not depend on the machine's load."""
LIMIT, RATE = MODEL.plane_limit, MODEL.plane_rate_limit
RATE_STEP = RATE * 0.01
CASES = [  # amplitude m, period s, the bound m, the plane for exact tracking rad
    (2.0, 8.0, 0.193, 0.58),
    (1.0, 6.0, 0.081, 0.56),
    (1.0, 8.0, 0.0, 0.29),
]


class UnlimitedRecorder(HistoryRecorder):
    """Also keeps the law's output before the actuator limits."""

    def start(self, times_ns, cage, batch_shape):
        super().start(times_ns, cage, batch_shape)
        self.unlimited = np.empty_like(self.plane)

    def record(self, k, state, measured, out):
        super().record(k, state, measured, out)
        self.unlimited[k] = out.unlimited


def closed_loop(settings, motion, duration, switches=(), before=None):
    plant = Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
    autopilot = DepthAutopilot(MODEL, settings)
    if before is not None:
        before(autopilot)
    recorder = UnlimitedRecorder()
    result = run_loop(plant, autopilot, motion, duration, switches, recorder=recorder)
    return result, recorder.unlimited, autopilot


@pytest.mark.parametrize("amplitude, period, table, exact", CASES)
def test_bound_reproduces_the_table_by_two_methods(amplitude, period, table, exact):
    pwl = periodic_bound(MODEL, amplitude, period, LIMIT, RATE, knots=100)
    assert pwl.converged
    assert pwl.exact_plane == pytest.approx(exact, abs=0.005)
    assert np.abs(pwl.plane).max() <= LIMIT + 1e-9
    assert np.abs(np.diff(np.append(pwl.plane, pwl.plane[0]))).max() <= RATE * period / 100 + 1e-9
    if table == 0.0:  # within the authority: the exact inverse, zero error
        assert pwl.rms < 1e-4
        return
    assert pwl.rms == pytest.approx(table, rel=0.01)
    fourier = fourier_bound(MODEL, amplitude, period, LIMIT, RATE, harmonics=40, samples=500)
    assert fourier.rms == pytest.approx(pwl.rms, rel=0.01)


def test_bound_without_limits_is_zero():
    assert periodic_bound(MODEL, 2.0, 8.0, 10.0, 100.0, knots=60).rms < 1e-6


@pytest.mark.parametrize("amplitude, period, table, exact", CASES)
def test_mpc_reaches_the_bound(amplitude, period, table, exact):
    bound = periodic_bound(MODEL, amplitude, period, LIMIT, RATE, knots=100).rms
    end = 30.0 + 2 * period  # two whole periods from 30 s
    result, _, autopilot = closed_loop(
        SETTINGS.with_changes(mode="mpc"), SineMotion(10.0, amplitude, period), end
    )
    rms = rms_window(result.time, result.depth_error, 30.0, end)
    target = max(1.1 * bound, 0.005)
    assert rms <= target, f"{amplitude} m / {period} s: RMS {rms:.4f} m, bound {bound:.4f} m"
    assert np.abs(result.plane).max() <= LIMIT + 1e-12
    assert np.abs(np.diff(result.plane)).max() <= RATE_STEP + 1e-12
    figures = autopilot.mpc_figures()
    assert figures["mpc_solves"] == result.time.size
    assert figures["mpc_fallback_lq"] <= 1  # a cold first solve may run out of time


def knot_depths_by_lsim(planes, x0, control_step, knot_step):
    """Depths at the plan's knots for the plane history the plan means (``planes[0]`` held over
    the first step, then linear between knots): scipy's lsim of the continuous model on a
    0.01 s grid (linear interpolation of the input is exact there)."""
    knots = np.concatenate(([0.0], control_step + knot_step * np.arange(planes.size)))
    grid = np.arange(int(round(knots[-1] / 0.01)) + 1) * 0.01
    output = np.eye(4)[3:4]
    plane = np.interp(grid, knots, np.concatenate(([planes[0]], planes)))
    _, depth, _ = signal.lsim((MODEL.A, MODEL.B[:, None], output, 0.0), plane, grid, X0=x0)
    return depth[np.searchsorted(grid, knots[1:] - 1e-9)]


def test_where_no_limit_binds_the_plan_is_the_exact_least_squares_optimum():
    """A small offset and a small cage motion (no limit binds): the plan is the minimizer of the
    MPC's cost found a second way, least squares (numpy's lstsq) on depths simulated by lsim,
    to 1e-6 rad, and OSQP was not called. A large one binds: OSQP's plan, within the limits."""
    settings = MpcSettings(time_limit=0.0)
    planner = PlanePlanner(MODEL, 0.01, LIMIT, RATE, settings)
    n, h = planner.problem.n, planner.problem.intervals
    # on the steady state of a 6 s sine (the frequency response), where the plane crosses zero
    omega = 2 * np.pi / 6.0
    response = np.linalg.solve(1j * omega * np.eye(4) - MODEL.A, MODEL.B)
    plane_phasor = 1.0 / response[3]  # per metre of heave
    phase = np.exp(1j * (np.pi / 2 - np.angle(plane_phasor)))

    def on_the_sine(amplitude):
        state = np.real(amplitude * response * plane_phasor * phase)
        previous = float(np.real(amplitude * plane_phasor * phase * np.exp(-1j * omega * 0.01)))
        depth = np.real(amplitude * phase * np.exp(1j * omega * planner.knot_times))
        return state, previous, depth

    x0, previous, reference = on_the_sine(0.05)
    x0[3] += 2e-4  # 0.2 mm off
    planner.solve(0, x0, previous, 0.0, reference)
    assert planner.unconstrained_solves == 1
    basis = np.array(
        [
            knot_depths_by_lsim(np.eye(n)[i], np.zeros(4), 0.01, settings.knot_step)
            for i in range(n)
        ]
    ).T
    free = knot_depths_by_lsim(np.zeros(n), x0, 0.01, settings.knot_step)
    difference = np.eye(n) - np.eye(n, k=-1)
    rows = np.vstack(
        [
            np.sqrt(h)[:, None] * basis,
            np.sqrt(settings.plane_weight * h)[:, None] * np.eye(n),
            np.sqrt(settings.rate_weight / h)[:, None] * difference,
        ]
    )
    target = np.concatenate(
        [
            np.sqrt(h) * (reference - free),
            np.zeros(n),
            np.sqrt(settings.rate_weight / h[0]) * previous * np.eye(n)[0],
        ]
    )
    expected = np.linalg.lstsq(rows, target, rcond=None)[0]
    assert np.abs(planner.plan.planes - expected).max() < 1e-6
    assert np.abs(expected).max() < LIMIT and np.abs(np.diff(expected)).max() < RATE * 0.1

    # 1 m: the exact plane, 0.56 rad, passes the limit
    big_state, big_previous, big_reference = on_the_sine(1.0)
    planner.solve(0, big_state, big_previous, 0.0, big_reference)
    assert planner.unconstrained_solves == 1 and planner.failures == 0
    planes = planner.plan.planes
    assert np.abs(planes).max() <= LIMIT + 1e-12 and np.abs(planes).max() > 0.99 * LIMIT


def test_failed_solves_fall_back_to_the_plan_then_to_the_lq_servo():
    """Forced failures: the plan's next move for as long as the plan lasts (its 2 s horizon), then the LQ
    servo; always within the limits, and the MPC takes over again when solves succeed."""
    settings = SETTINGS.with_changes(
        mode="mpc", mpc=MpcSettings(horizon=2.0, knot_step=0.25, time_limit=0.0)
    )
    motion = SineMotion(10.0, 1.0, 8.0)
    failing = 300  # 3 s of failed solves from 20 s: 2 s on the plan, 1 s on the LQ servo

    class Failing(UnlimitedRecorder):
        def record(self, k, state, measured, out):
            super().record(k, state, measured, out)
            if k == 2000:
                self.autopilot.planners[0].fail_next = failing

    plant = Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
    autopilot = DepthAutopilot(MODEL, settings)
    recorder = Failing()
    recorder.autopilot = autopilot
    result = run_loop(plant, autopilot, motion, 30.0, recorder=recorder)
    figures = autopilot.mpc_figures()
    assert figures["mpc_solve_failures"] >= failing
    plan_steps = int(round((2.0 - 0.01) / 0.01))  # the plan's knots reach 2.0 s − one step ahead
    assert figures["mpc_fallback_plan"] >= plan_steps - 1
    assert figures["mpc_fallback_lq"] >= failing - plan_steps - 1
    assert np.abs(result.plane).max() <= LIMIT + 1e-12
    assert np.abs(np.diff(result.plane)).max() <= RATE_STEP + 1e-12
    after = rms_window(result.time, result.depth_error, 26.0, 30.0)
    assert after < 0.01, f"after the failures: RMS {after:.4f} m"


def test_plan_fallback_replays_the_last_plan():
    """One failed solve: the command is the last plan read one step on (not a stale hold)."""
    settings = SETTINGS.with_changes(
        mode="mpc", mpc=MpcSettings(time_limit=0.0)
    )  # no late solve: exact counts
    autopilot = DepthAutopilot(MODEL, settings)
    plant = Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
    motion = SineMotion(10.0, 1.0, 8.0)
    cage = motion.sample(np.arange(1501) * 0.01)
    for k in range(1501):
        t_ns = k * 10_000_000
        autopilot.update_reference(t_ns, cage.depth[k], cage.heave_rate[k])
        if k == 1500:
            plan = autopilot.planners[0].plan
            expected = plan.at(t_ns + 10_000_000)
            autopilot.planners[0].fail_next = 1
        out = autopilot.compute(t_ns, plant.measure())
        plant.step(out.plane)
    assert autopilot.mpc_figures()["mpc_fallback_plan"] == 1
    assert float(out.unlimited) == pytest.approx(expected, abs=1e-12)
    assert expected != pytest.approx(float(plan.planes[0]), abs=1e-6)  # it moved on


def test_switches_between_all_modes_are_bumpless():
    """mpc → lq_servo → smc → mpc → smc → lq_servo → mpc on the saturating 2 m / 8 s heave: at
    every switch the command moves by at most one rate step, and the law's own output (before the
    limiter) by at most one rate step beyond the old law's distance from the applied plane (the
    MPC plans from the applied plane; a rate-limited old law may have been ahead of it)."""
    order = ["lq_servo", "smc", "mpc", "smc", "lq_servo", "mpc"]
    switches = [ModeSwitch(20.0 + 3.7 * i, mode) for i, mode in enumerate(order)]
    result, unlimited, _ = closed_loop(
        SETTINGS.with_changes(mode="mpc"), SineMotion(10.0, 2.0, 8.0), 44.0, switches
    )
    steps = [int(round(s.time / 0.01)) for s in switches]
    jumps = np.array([abs(unlimited[k] - unlimited[k - 1]) for k in steps])
    ahead = np.array([abs(unlimited[k - 1] - result.plane[k - 1]) for k in steps])
    assert np.all(jumps <= RATE_STEP + ahead + 1e-9), (
        f"law jumps at the switches {np.round(jumps, 5)} rad"
    )
    assert max(abs(result.plane[k] - result.plane[k - 1]) for k in steps) <= RATE_STEP + 1e-12


def test_mode_and_mpc_section_from_the_design_file():
    assert "mpc" in MODES
    settings = settings_from_mapping(
        {"mpc": {"horizon": 6.0, "knot_step": 0.2, "max_iter": 100}}, "x.yaml"
    )
    assert settings.mpc == MpcSettings(horizon=6.0, knot_step=0.2, max_iter=100)
    with pytest.raises(ConfigError, match=r"x.yaml.*mpc.knot_step"):
        settings_from_mapping({"mpc": {"knot_step": 0.0}}, "x.yaml")
    with pytest.raises(ConfigError, match=r"mpc.horizon"):
        settings_from_mapping({"mpc": {"horizon": 0.1, "knot_step": 0.25}}, "x.yaml")
    with pytest.raises(ConfigError, match=r"mpc.gain_time"):
        settings_from_mapping({"mpc": {"gain_time": -1.0}}, "x.yaml")
    with pytest.raises(ConfigError, match=r"mpc.solver"):
        settings_from_mapping({"mpc": {"solver": 1.0}}, "x.yaml")


def test_auv_bound_prints_the_table_row(capsys):
    assert cli_main(["bound", "--reference", "sine:1:6", "--knots", "60", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"] and report["exact_plane_rad"] == pytest.approx(0.56, abs=0.005)
    assert report["bound_rms_m"] == pytest.approx(0.081, rel=0.01)
    assert report["fourier_check_rms_m"] == pytest.approx(report["bound_rms_m"], rel=0.01)
    assert cli_main(["bound", "--reference", "sea_state"]) == 2
    assert "sine:AMPLITUDE:PERIOD or sea_state:N" in capsys.readouterr().err


# -- model error: the plane's effectiveness ---------------------------------------------
def linear_trim(d):
    """A trim whose plane is d·[0.5, 2] and whose state is d₀ on θ (tests' stand-in)."""
    d = np.asarray(d, float)
    state = np.zeros(d.shape[:-1] + (4,))
    state[..., 1] = d[..., 0]
    return state, d @ np.array([0.5, 2.0])


@pytest.mark.parametrize("c1, gain", [(1 / 3, 2 / 3), (-0.5, 1.5), (0.02, 1.0)])
def test_plane_gain_is_read_from_the_disturbance_that_follows_the_plane(c1, gain):
    """d̂ = a₀ + a₁·δ with δ_t(a₁) = c₁: g = 1 − c₁ and the trim of a₀, not of the current d̂;
    within the deadband (c₁ = 0.02) g = 1 and the current d̂'s trim (the plain planner)."""
    a0, a1 = np.array([0.01, -0.02]), np.array([c1, 0.0]) / 0.5
    fit = PlaneGainEstimator(linear_trim, memory=20.0, plane_limit=LIMIT)
    for k in range(1000):  # exact from one period on: d̂ is exactly linear in δ
        plane = 0.3 * np.sin(2 * np.pi * k * 0.01 / 8.0)
        d = a0 + a1 * plane
        g, state, trim = fit.update(np.array(plane), d, 0.01)
    assert float(g) == pytest.approx(gain, abs=1e-6)
    expected = a0 if gain != 1.0 else d
    assert float(trim) == pytest.approx(float(linear_trim(expected)[1]), abs=1e-9)
    assert float(state[1]) == pytest.approx(expected[0], abs=1e-9)
    still = PlaneGainEstimator(linear_trim, memory=20.0, plane_limit=LIMIT)
    for _ in range(100):  # not excited: the current d̂, g = 1
        g, _, trim = still.update(np.array(0.01), a0 + a1 * 0.01, 0.01)
    assert float(g) == 1.0
    assert float(trim) == pytest.approx(float(linear_trim(a0 + a1 * 0.01)[1]))


def test_mpc_reaches_the_truths_bound_when_the_plane_is_weaker_than_the_model():
    """The worst uniform corner of the ±20 % box on the 2 m / 8 s heave: hydrodynamics ×1.2 and
    plane ×0.8 (A unchanged, B ×2/3 against the model); the bound of the truth (periodic_bound on
    the truth's model) is reached within 10 % and the LQ servo beaten (without the plane-gain fit
    the MPC gave 1.56 m here)."""
    truth = MODEL.scaled(np.full(len(HYDRODYNAMIC_ENTRIES), 1.2), 0.8)
    bound = periodic_bound(truth, 2.0, 8.0, LIMIT, RATE, knots=100).rms
    end = 30.0 + 2 * 8.0
    rms = {}
    for mode in ("mpc", "lq_servo"):
        plant = Plant(truth, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
        autopilot = DepthAutopilot(MODEL, SETTINGS.with_changes(mode=mode))
        result = run_loop(plant, autopilot, SineMotion(10.0, 2.0, 8.0), end)
        rms[mode] = rms_window(result.time, result.depth_error, 30.0, end)
    assert bound == pytest.approx(0.600, rel=0.01)
    assert rms["mpc"] <= 1.1 * bound, rms
    assert rms["mpc"] < rms["lq_servo"], rms


# -- the oracle of a record ------------------------------------------------------------
@pytest.mark.parametrize("amplitude, period, table", [(2.0, 8.0, 0.193), (1.0, 6.0, 0.081)])
def test_oracle_of_a_sine_record_is_the_periodic_bound_once_transients_are_excluded(
    amplitude, period, table
):
    """The finite-horizon QP (OSQP, time domain, free start) on 12 periods of a sine: over the
    middle six the periodic bound (SLSQP, Parseval); the ends are transients (the free start
    and the unpenalized end let it do better there)."""
    duration = 12 * period
    times = np.arange(int(round(duration / 0.01)) + 1) * 0.01
    cage = 10.0 + amplitude * np.sin(2 * np.pi * times / period)
    oracle = record_bound(MODEL, times, cage, LIMIT, RATE, knot_step=0.1)
    assert oracle.status == "solved"
    assert np.abs(oracle.plane).max() <= LIMIT + 1e-6
    assert np.abs(np.diff(oracle.plane)).max() <= RATE * 0.1 + 1e-6
    middle = (oracle.times >= 3 * period - 1e-9) & (oracle.times < 9 * period - 1e-9)
    steady = float(np.sqrt(np.mean(oracle.error[middle] ** 2)))
    periodic = periodic_bound(MODEL, amplitude, period, LIMIT, RATE, knots=100).rms
    assert steady == pytest.approx(periodic, rel=0.01)
    assert periodic == pytest.approx(table, rel=0.01)
    assert oracle.rms < steady  # over the whole record the ends are cheaper


def test_oracle_without_limits_is_the_exact_inverse_and_no_causal_controller_beats_it():
    """Sea state 5, 40 s: without limits the QP tracks exactly (the exact inverse, error ~0);
    with them the oracle is above zero and below the MPC on the same record (linear plant, the
    MPC's preview the cage predictor's forecast)."""
    motion, start = parse_reference("sea_state:5", seed=1)
    duration, window = 40.0, (10.0, 40.0)
    times = np.arange(int(round(duration / 0.01)) + 1) * 0.01
    cage = np.asarray(motion.sample(times).depth)
    free = record_bound(MODEL, times, cage, 1e3, 1e4, window)
    assert free.rms < 1e-4
    oracle = record_bound(MODEL, times, cage, LIMIT, RATE, window)
    assert oracle.status == "solved" and oracle.rms > 0.01
    plant = Plant(MODEL, PlantSettings(initial_state=(0.0, 0.0, 0.0, start)))
    result = run_loop(
        plant, DepthAutopilot(MODEL, SETTINGS.with_changes(mode="mpc")), motion, duration
    )
    mpc = rms_window(result.time, result.depth_error, *window)
    assert oracle.rms < mpc


@pytest.mark.parametrize(
    "sea_state, seed, duration",
    [(5, 0, 120.0), (3, 2, 90.0)],
    ids=["beyond the planes", "within authority"],
)
def test_under_an_irregular_sea_the_mpc_is_near_the_oracle_and_beats_lq(sea_state, seed, duration):
    """The foreign cage's 2 Hz samples 0.5 s late through the cage predictor as the node receives
    them (the preview the predictor's forecast, never the truth), RMS over 30 s – end, beside
    the oracle of the same record and the LQ servo with feedforward:

    * sea state 5 (the limits bind): within 1.3× the oracle (1.09×; LQ 3.2×);
    * sea state 3 (the planes can follow exactly: the oracle is ~0): within the 5 mm floor that
      replaces the ratio, below the LQ servo (0.018 against 0.054 mm), every solve the exact
      unconstrained optimum once the capture is over.

    Figures when written; the 600 s records of sea states 3–5 are benchmarks/mpc_sea.py's."""
    motion, _ = parse_reference(f"sea_state:{sea_state}", seed=seed)
    window = (30.0, duration)
    heave = RecordedHeave(motion, duration + 5)
    recorded = heave.t <= duration + 1e-9
    oracle = record_bound(MODEL, heave.t[recorded], heave.z[recorded], LIMIT, RATE, window)
    samples = ForeignSampler(2.0, latency=0.5).samples(heave, duration + 5)
    mpc, autopilot = sampled_closed_loop("mpc", heave, samples, SETTINGS, duration, window)
    lq, _ = sampled_closed_loop("lq_servo", heave, samples, SETTINGS, duration, window)
    print(f"sea state {sea_state}: oracle {oracle.rms:.6f} m, MPC {mpc:.6f} m, LQ {lq:.6f} m")
    assert oracle.status == "solved" and mpc < lq
    figures = autopilot.mpc_figures()
    assert figures["mpc_fallback_plan"] == 0 and figures["mpc_fallback_lq"] == 0
    if sea_state == 5:
        assert oracle.rms > 0.05 and mpc <= 1.3 * oracle.rms  # the limits bind
    else:
        assert oracle.rms < 1e-6 and mpc < 0.005
        assert figures["mpc_solves"] - figures["mpc_unconstrained_solves"] < 100


def test_auv_bound_sea_state_reports_the_oracle(capsys):
    argv = ["bound", "--reference", "sea_state:4", "--seed", "2", "--duration", "30"]
    assert cli_main([*argv, "--settle", "5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["converged"] and report["window_s"] == [5.0, 30.0]
    assert report["unlimited_check_rms_m"] < 1e-4
    assert 0.0 <= report["oracle_rms_m"] < report["cage_std_m"]
    assert report["oracle_peak_plane_rad"] <= LIMIT + 1e-6
    assert cli_main([*argv, "--settle", "30"]) == 2
    assert "--settle" in capsys.readouterr().err
