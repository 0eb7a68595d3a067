"""Monte-Carlo study: batch == single run, statistics, unstable runs (no ROS; the CLI: test_cli_montecarlo)."""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest
import scipy.signal
from conftest import CONFIG_DIR
from distributed import Client
from threadpoolctl import threadpool_info

from auv_cage_target.motions import SineMotion
from auv_controllers.design import required_plane, required_planes
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim import kernel
from auv_sim import metrics as tm
from auv_sim import montecarlo as mc
from auv_sim.cluster import TASK_RUN_STEPS, batch_bounds, open_client, worker_count
from auv_sim.simulation import simulate

NOISE = (0.001, 0.001, 0.005, 0.02)


@pytest.fixture(scope="module")
def model():
    return load_vehicle(CONFIG_DIR / "vehicle.yaml")


@pytest.fixture(scope="module")
def settings():
    return load_settings(CONFIG_DIR / "autopilot_paper.yaml")


def make_study(
    model, settings, runs=6, uncertainty=0.2, noise=NOISE, duration=20.0, seed=3, kind="linear"
):
    plant = PlantSettings(
        model_kind=kind, noise_std=noise, noise_seed=seed, initial_state=(0, 0, 0, 10.0)
    )
    return mc.Study(
        model,
        settings,
        SineMotion(10.0, 1.0, 8.0),
        duration,
        plant,
        mc.draw_truths(runs, uncertainty, seed),
        settle=5.0,
    )


@pytest.mark.parametrize(
    "mode, kind, profile",
    [
        ("lq_servo", "linear", "autopilot_paper.yaml"),
        ("smc", "linear", "autopilot_paper.yaml"),
        ("lq_servo", "nonlinear", "autopilot_paper.yaml"),
        # Kalman filter (w unmeasured, 2 disturbances), resonator, governor
        ("lq_servo", "linear", "autopilot.yaml"),
        ("smc", "linear", "autopilot.yaml"),
        ("mpc", "linear", "autopilot.yaml"),  # one OSQP planner per run of the batch
    ],
)
def test_batch_run_equals_single_run_of_the_same_draw(model, settings, mode, kind, profile):
    """Run i of a batch is the single run i bit for bit (issue 7: "identical"), metrics included."""
    if profile != "autopilot_paper.yaml":
        settings = load_settings(CONFIG_DIR / profile)
    if mode == "mpc":  # no wall-time limit per solve: a late solve would fall back in one run only
        settings = settings.with_changes(mpc=dataclasses.replace(settings.mpc, time_limit=0.0))
    # the MPC's 15 runs (batch, streamed, three singles) at one OSQP solve a step: 8 s of them
    study = make_study(model, settings, kind=kind, duration=8.0 if mode == "mpc" else 20.0)
    batch = simulate(study.scenario(mode))
    streamed = study.run_mode(mode, keep_run=4)
    # mpc: the plane-gain fit's batched trim parts from the single run's by ulps (1e-11 m after
    # 8 s, measured); every other law is bit-equal
    same = (
        np.testing.assert_array_equal
        if mode != "mpc"
        else lambda a, b: np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    )
    for i in (0, 4, 5):
        single = simulate(study.scenario(mode, run=i))
        same(batch.state[:, i], single.state)
        same(batch.plane[:, i], single.plane)
        same(batch.sigma[:, i], single.sigma)
        # the streamed metrics of run i are those of the single run, computed by tools.metrics
        expected = tm.run_summary(
            single.time,
            single.state[:, 3],
            single.reference,
            single.plane,
            settle=study.settle,
            plane_limit=model.plane_limit,
        )
        for name in mc.METRICS:
            assert streamed["metrics"][name][i] == pytest.approx(
                expected[name], rel=1e-9, abs=1e-12
            ), name
    for i in (
        0,
        4,
        5,
    ):  # the streamed metrics of the batch equal tools.metrics on the batch's history
        expected = tm.run_summary(
            batch.time,
            batch.state[:, i, 3],
            batch.reference[:, i],
            batch.plane[:, i],
            settle=study.settle,
            plane_limit=model.plane_limit,
        )
        for name in mc.METRICS:
            assert streamed["metrics"][name][i] == pytest.approx(
                expected[name], rel=1e-9, abs=1e-12
            ), name
    same(streamed["kept"]["state"], batch.state[:, 4])
    np.testing.assert_array_equal(streamed["kept"]["measured"], batch.measured[:, 4])
    if mode in (
        "lq_servo",
        "mpc",
    ):  # (SMC with ±20 % coefficients does go unstable: see docs/robustness.md)
        assert not streamed["unstable"].any()


@pytest.fixture(scope="module")
def threads():
    """An in-process Dask cluster (threads): the batching and streaming code, without processes
    (tests/test_montecarlo_cluster.py starts real ones)."""
    with Client(processes=False, n_workers=2, threads_per_worker=1, dashboard_address=None) as c:
        yield c


@pytest.mark.parametrize("engine", ["numpy", "kernel"])
def test_batches_on_a_cluster_equal_one_batch(model, settings, threads, monkeypatch, engine):
    """Batches (each its own task, noise offset by its first run) merge into the very same result."""
    study = make_study(model, settings, runs=7, duration=10.0)
    one = study.run_mode("lq_servo", keep_run=5, engine=engine)
    monkeypatch.setattr(mc, "TASK_RUN_STEPS", 1)
    monkeypatch.setattr(mc, "NUMPY_TASK_RUN_STEPS", 1)
    fractions = []
    shared = study.run_mode(
        "lq_servo", keep_run=5, client=threads, engine=engine, progress=fractions.append
    )
    assert one["batches"] == 1 and shared["batches"] == 7 and shared["workers"] == 2
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(fractions) == 7
    for name in mc.METRICS:
        np.testing.assert_array_equal(shared["metrics"][name], one["metrics"][name], err_msg=name)
    np.testing.assert_array_equal(shared["envelope"], one["envelope"])
    np.testing.assert_array_equal(shared["unstable"], one["unstable"])
    np.testing.assert_array_equal(shared["kept"]["state"], one["kept"]["state"])


def test_batch_bounds_hold_enough_work_and_split_evenly():
    assert batch_bounds(1000, 6001, 1) == [(0, 1000)]  # one worker: one batch
    assert batch_bounds(10, 100, 2, min_run_steps=300) == [(0, 3), (3, 7), (7, 10)]
    assert batch_bounds(7, 1, 2, min_run_steps=1) == [(i, i + 1) for i in range(7)]
    # at most TASKS_PER_WORKER per worker, each >= the minimum work
    bounds = batch_bounds(20000, 6001, 2)
    assert len(bounds) == 8 and all((b - a) * 6001 >= TASK_RUN_STEPS for a, b in bounds)


def test_a_study_has_a_worker_per_cpu_up_to_eight(monkeypatch):
    for cpus, workers in ((2, 2), (4, 4), (16, 8), (1, 1)):
        monkeypatch.setattr(mc.os, "cpu_count", lambda cpus=cpus: cpus)
        assert mc.default_workers(20000) == workers
        assert mc.default_workers(150) == 1


def blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_a_kernel_study_runs_in_threads_of_this_process(model, settings, monkeypatch):
    """open_client(threads=True), what a study all in the kernel runs on: one in-process worker
    of N threads (the kernel's entry points release the GIL), BLAS at one thread while it is
    open and as before after; seven batches on it give the one-batch result bit for bit."""
    assert kernel.run_block.targetoptions["nogil"] and kernel.draw_noise.targetoptions["nogil"]
    study = make_study(model, settings, runs=7, duration=6.0)
    one = study.run_paired(mc.MODES, keep_run=3, engine="kernel")
    monkeypatch.setattr(mc, "TASK_RUN_STEPS", 1)
    before = blas_threads()
    with open_client(None, 2, threads=True) as client:
        assert client.scheduler.address.startswith("inproc://")
        assert len(client.nthreads()) == 1 and worker_count(client) == 2
        assert blas_threads() == [1] * len(before)
        threaded = study.run_paired(mc.MODES, keep_run=3, client=client, engine="kernel")
    assert blas_threads() == before
    for mode, (result, nominal) in threaded.items():
        assert result["batches"] == 7 and result["workers"] == 2
        for got, want in zip((result, nominal), one[mode]):
            for name in mc.METRICS:
                np.testing.assert_array_equal(got["metrics"][name], want["metrics"][name])
            np.testing.assert_array_equal(got["envelope"], want["envelope"])
        for name, values in one[mode][0]["kept"].items():
            np.testing.assert_array_equal(result["kept"][name], values, err_msg=name)


def test_a_batch_sends_the_draw_not_the_drawn_models(model, settings):
    """A task's study pickles the draw's factors; its truths, drawn again where it is
    unpickled, are the same models. Truths given as such (the nominal runs) travel as given."""
    study = make_study(model, settings, runs=400)
    part = study.batch(100, 300)
    sent = pickle.dumps(part)
    assert len(sent) < 200 * 8 * 20  # the 10 factors of each run, and the rest of the study
    received = pickle.loads(sent)
    assert len(received.truths) == 200
    for got, want in zip(received.truths, study.truths[100:300]):
        np.testing.assert_array_equal(got.A, want.A)
        np.testing.assert_array_equal(got.B, want.B)
    nominal = dataclasses.replace(study, truths=[model] * 400).batch(0, 200)
    assert not nominal.truths_from_draw
    assert all(
        t.A.tobytes() == model.A.tobytes() for t in pickle.loads(pickle.dumps(nominal)).truths
    )


def test_a_failing_batch_is_reported_not_hung(model, settings, monkeypatch):
    """Its own in-process cluster: the batch still running beside the failed one (in a thread
    of this process, BLAS limited to one thread) has ended when the cluster is closed; on the
    shared one it ran on into the next test, which then saw 1 BLAS thread before and 2 after."""
    study = make_study(model, settings, runs=4, duration=2.0)
    original = mc.Study._run_shard

    def fail_in_batch(self, mode, first, stop, progress, keep_run, engine="numpy", envelope=True):
        if self.plant.run_index + first == 2:  # one batch fails: the report names it
            raise RuntimeError("boom in the batch")
        return original(self, mode, first, stop, progress, keep_run, engine, envelope)

    monkeypatch.setattr(mc.Study, "_run_shard", fail_in_batch)
    monkeypatch.setattr(mc, "TASK_RUN_STEPS", 1)
    with (
        Client(processes=False, n_workers=2, threads_per_worker=1, dashboard_address=None) as own,
        pytest.raises(RuntimeError, match=r"runs 2\.\.2 failed: RuntimeError: boom in the batch"),
    ):
        study.run_mode("lq_servo", client=own)


def test_every_batch_runs_blas_single_threaded_and_the_caller_gets_its_pools_back(
    model, settings, monkeypatch, tmp_path
):
    """The processes are the parallelism: BLAS pools of one thread in each batch, restored after."""
    study = make_study(model, settings, runs=4, duration=1.0)
    original = mc.Study._run_shard

    def noting_threads(self, mode, first, stop, progress, keep_run, engine="numpy", envelope=True):
        (tmp_path / f"batch_{self.plant.run_index + first}").write_text(json.dumps(blas_threads()))
        return original(self, mode, first, stop, progress, keep_run, engine, envelope)

    before = blas_threads()
    assert before, "numpy's BLAS is not visible to threadpoolctl"
    monkeypatch.setattr(mc.Study, "_run_shard", noting_threads)
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as one:
        study.run_mode("lq_servo", client=one)  # one worker: one batch, as a task
    assert json.loads((tmp_path / "batch_0").read_text()) == [mc.BLAS_THREADS] * len(before)
    assert blas_threads() == before


def test_truths_differ_from_the_design_within_the_uncertainty(model):
    draw = mc.draw_truths(500, 0.2, 1)
    assert np.all(np.abs(draw.factors - 1) <= 0.2) and np.all(
        np.abs(draw.input_factors - 1) <= 0.2
    )
    assert np.abs(draw.factors - 1).max() > 0.19  # the whole range is used
    truth = draw.truths(model)[7]
    assert not np.allclose(truth.system_matrix, model.system_matrix)
    assert truth.input_matrix[0] == pytest.approx(model.input_matrix[0] * draw.input_factors[7])
    assert truth.system_matrix[3, 1] == model.system_matrix[3, 1]  # kinematics are not perturbed
    # run 0 of a draw does not depend on N
    np.testing.assert_array_equal(mc.draw_truths(3, 0.2, 1).factors[0], draw.factors[0])


def test_no_uncertainty_no_noise_every_run_is_the_nominal_run(model, settings):
    study = make_study(model, settings, runs=5, uncertainty=0.0, noise=(0.0,) * 4)
    nominal = simulate(dataclasses.replace(study.scenario("lq_servo"), truth=None))
    batch = simulate(study.scenario("lq_servo"))
    for i in range(5):
        np.testing.assert_allclose(batch.state[:, i], nominal.state, atol=1e-9, rtol=0)
    streamed = study.run_mode("lq_servo")
    for name in mc.METRICS:
        values = streamed["metrics"][name]
        assert np.ptp(values) <= 1e-9 * max(1.0, abs(values[0])), name


def test_unstable_runs_are_detected_and_masked(model, settings):
    study = make_study(model, settings, runs=4, duration=40.0)
    truths = list(study.truths)
    truths[1] = model.scaled(np.ones(9), -1.0)  # plane acts the wrong way: positive feedback
    a = model.system_matrix.copy()
    a[0, 1] = 20000.0  # strongly unstable pitch (a restoring moment of the wrong sign)
    truths[2] = model.with_matrices(model.mass_matrix, a, model.input_matrix)
    study.truths = truths
    result = study.run_mode("lq_servo")
    assert result["unstable"].tolist() == [False, True, True, False]
    assert result["diverged"][2]
    table = mc.summarize(result)
    assert table["unstable_runs"] == 2 and table["unstable_fraction"] == 0.5
    stable = result["metrics"]["rms_depth_error_m"][[0, 3]]
    assert table["rms_depth_error_m"]["worst"] == pytest.approx(stable.max())
    assert (
        np.isfinite(table["rms_depth_error_m"]["worst"])
        and table["rms_depth_error_m"]["worst"] < 1.0
    )


def test_growing_error_counts_as_unstable(model, settings):
    recorder = mc.MetricsRecorder(settle=0.0, plane_limit=0.4, keep_run=None)
    times = np.arange(401) * 10_000_000

    class Cage:
        depth = np.zeros(401)

    recorder.start(times, Cage, (2,))

    class Out:
        pass

    for k in range(401):
        out = Out()
        out.reference = type("R", (), {"depth": 0.0})()
        out.plane = np.zeros(2)
        z = np.array([0.1 * np.sin(k / 5), 0.1 * np.exp(k / 40.0) * np.sin(k / 5)])
        recorder.record(k, np.column_stack([np.zeros((2, 3)), z]), None, out)
    result = recorder.finish()
    assert result["growing"].tolist() == [False, True]
    assert result["unstable"].tolist() == [False, True]


def test_corner_draw_is_every_sign_pattern_once(model):
    draw = mc.corner_truths(0.2)
    assert draw.factors.shape == (1024, 9) and draw.input_factors.shape == (1024,)
    table = np.column_stack([draw.factors, draw.input_factors])
    np.testing.assert_allclose(np.abs(table - 1.0), 0.2, rtol=1e-12)
    assert len({tuple(np.sign(row - 1.0)) for row in table}) == 1024
    assert mc.corner_truths(0.2, 0.1).input_factors.max() == pytest.approx(1.1)


def test_nominal_ratio_matches_a_recomputation(model, settings):
    study = make_study(model, settings, runs=8, duration=15.0)
    result = study.run_mode("lq_servo", keep_run=None)
    nominal = study.run_nominal("lq_servo")
    # paired: run i again with the design model as truth and run i's noise (an independent simulate())
    for i in (0, 5):
        single = simulate(dataclasses.replace(study.scenario("lq_servo", i), truth=model))
        error = single.depth_error[single.time >= study.settle]
        assert nominal["metrics"]["rms_depth_error_m"][i] == pytest.approx(
            np.sqrt(np.mean(error**2)), rel=1e-9
        )
    table = mc.summarize(result, nominal)
    ratio = np.asarray(result["metrics"]["rms_depth_error_m"]) / np.asarray(
        nominal["metrics"]["rms_depth_error_m"]
    )
    assert table["rms_over_nominal"]["worst"] == pytest.approx(ratio.max(), rel=1e-12)
    assert table["rms_over_nominal"]["median"] == pytest.approx(np.median(ratio), rel=1e-12)
    assert table["rms_over_nominal"]["p95"] == pytest.approx(
        np.percentile(ratio, 95, method="higher"), rel=1e-12
    )
    assert table["rms_over_nominal"]["beyond_2x"] == int((ratio > 2).sum())
    assert "RMS / paired nominal" in mc.format_table({"lq_servo": table})


@pytest.mark.filterwarnings(
    "ignore:Badly conditioned filter coefficients"
)  # scipy's ss→tf on this model
def test_required_plane_matches_a_second_method(model):
    """1/|G_zδ(jω)| by python-control against scipy.signal.freqresp of the same model."""
    c = np.zeros((1, 4))
    c[0, 3] = 1.0
    for period in (5.0, 8.0, 12.0):
        _, response = scipy.signal.freqresp(
            (model.A, model.B[:, None], c, np.zeros((1, 1))), [2 * np.pi / period]
        )
        assert required_plane(model, 1.0, period) == pytest.approx(
            1.0 / abs(response[0]), rel=1e-9
        )
    assert required_plane(model, 1.0, 8.0) == pytest.approx(
        0.2897, abs=1e-4
    )  # 1 m / 8 s: 72 % of 0.4 rad
    with pytest.raises(ValueError):
        required_plane(model, 1.0, 0.0)


def test_batched_required_plane_equals_the_one_by_one(model):
    truths = mc.draw_truths(50, 0.2, 4).truths(model)
    expected = [required_plane(t, 1.2, 8.0) for t in truths]
    np.testing.assert_allclose(required_planes(truths, 1.2, 8.0), expected, rtol=1e-12)


@pytest.mark.parametrize("batches", [1, 3], ids=["one batch here", "three on a cluster"])
def test_modes_run_together_equal_each_mode_and_its_nominal_alone(
    model, settings, threads, monkeypatch, batches
):
    """run_paired (the kernel's four loops of a run in one call) is run_mode + run_nominal of
    each mode, bit for bit; the nominal run is the design model with the run's own noise."""
    study = make_study(model, settings, runs=6, duration=12.0)
    alone = {
        mode: (
            study.run_mode(mode, keep_run=2, engine="kernel"),
            study.run_nominal(mode, engine="kernel"),
        )
        for mode in mc.MODES
    }
    if batches > 1:
        monkeypatch.setattr(mc, "TASK_RUN_STEPS", 2 * 4 * 1201)  # two runs of 4 loops per task
    client = threads if batches > 1 else None
    together = study.run_paired(mc.MODES, keep_run=2, client=client, engine="kernel")
    assert study.stages(mc.MODES, "kernel") == [list(mc.MODES)]
    for mode, (result, nominal) in together.items():
        assert result["batches"] == batches and result["engine"] == "kernel"
        expected, expected_nominal = alone[mode]
        for got, want in ((result, expected), (nominal, expected_nominal)):
            for name in mc.METRICS:
                np.testing.assert_array_equal(got["metrics"][name], want["metrics"][name])
            for key in ("unstable", "diverged", "growing", "envelope", "envelope_time"):
                np.testing.assert_array_equal(got[key], want[key], err_msg=key)
        for name, values in expected["kept"].items():
            np.testing.assert_array_equal(result["kept"][name], values, err_msg=name)
        assert nominal["kept"] is None and nominal["envelope"].shape == (0, 6)
        # the nominal runs differ from each other by their noise only
        rms = nominal["metrics"]["rms_depth_error_m"]
        assert np.ptp(rms) > 0 and np.ptp(rms) < 0.5 * np.median(rms)
