"""Re-measure the real-cage table (docs/cage.md): every cage source, both modes, offline, in the
lockstep sim-time graph and in real time.

The graph is the autopilot node between two processes the project did not write:
tests/foreign_vehicle.py (its own nonlinear vehicle) and tests/foreign_cage_node.py (its own
sine or a replayed ``auv cage`` record, with the row's rate, latency and noise), or the
project's own cage node for the own-cage rows. RMS depth error over 30–90 s against the true
cage. Offline is tests/test_cage_predictor.py's closed loop on the same samples.

    python benchmarks/cage_table.py [--clocks sim wall] [--rows NAME ...] [--out FILE]
    python benchmarks/cage_table.py --bound [--out FILE]

``--bound`` measures instead what the sea-state row can reach at best: the optimal linear
(Wiener / kriging) prediction of the cage from its 2 Hz samples 0.5 s late given the *true*
spectrum of the sea (auv_cage_target: the ITTC spectrum times the cage's RAO), and the closed
loop fed that prediction, at depth noise 0, 0.1 and 1 mm.

Each graph run gets its own ROS domain (230, 231: outside the tests' locked 10–229).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from foreign_cage import ForeignSampler, RecordedHeave, ReplayHeave, SineHeave  # noqa: E402
from test_cage_predictor import DESIGN, closed_loop  # noqa: E402

from auv_cage_target.motions import make_motion  # noqa: E402
from auv_cage_target.sea_state import BAND_HIGH, BAND_LOW  # noqa: E402
from auv_controllers.cage_predictor import CagePredictor  # noqa: E402
from auv_controllers.reference import ReferenceSignal  # noqa: E402

AUV = str(Path(sys.executable).parent / "auv")
DURATION = 90.0
RECORD = DURATION + 30
"""s of cage record the foreign cage node draws (its ``--stop``), and so offline: the sampler's
noise depends on the record's length, and the offline and graph columns must see one draw."""
ROWS = {
    "own cage node, 100 Hz": dict(own=True),
    "foreign, 100 Hz, on time": dict(rate_hz=100.0),
    "foreign, 20 Hz, on time": dict(rate_hz=20.0, seed=2),
    "foreign, 5 Hz": dict(rate_hz=5.0),
    "foreign, 2 Hz": dict(rate_hz=2.0),
    "foreign, 2 Hz, 0.5 s late": dict(rate_hz=2.0, latency=0.5),
    "foreign, 2 Hz, 0.5 s late, 2 cm": dict(rate_hz=2.0, latency=0.5, noise=0.02),
    "foreign, 1 Hz, 1 s late, 5 cm, depth only": dict(
        rate_hz=1.0, latency=1.0, noise=0.05, depth_only=True
    ),
    "own cage node, sea state 4, 100 Hz": dict(own=True, sea=True),
    "foreign, sea state 4 replayed, 2 Hz, 0.5 s late": dict(rate_hz=2.0, latency=0.5, sea=True),
    "foreign, sea state 4 replayed, 2 Hz, 0.5 s late, 1 cm": dict(
        rate_hz=2.0, latency=0.5, noise=0.01, sea=True
    ),
}


def sampler_of(row: dict) -> ForeignSampler:
    keys = ("rate_hz", "latency", "noise", "depth_only", "seed")
    return ForeignSampler(**{k: row[k] for k in keys if k in row})


def offline(row: dict, mode: str, heave) -> float:
    samples = (ForeignSampler(100.0) if row.get("own") else sampler_of(row)).samples(heave, RECORD)
    return closed_loop(mode, heave, samples)[0]


def graph(row: dict, mode: str, clock: str, heave, sea_csv: Path, domain: int) -> float:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "driver.csv"
        launch_log = Path(tmp) / "launch.log"
        launch_out = launch_log.open("w")  # the own cage logs its time origin there
        origin = 0.0
        sim = ["--sim-time"] if clock == "sim" else []
        start_depth = float(heave(np.array([0.0]))[0][0])
        procs = []
        try:
            if row.get("own"):
                motion = (
                    [
                        "-p",
                        "cage_target.motion:=replay",
                        "-p",
                        f"cage_target.replay_file:={sea_csv}",
                        "-p",
                        "cage_target.time_origin:=start",  # the record from its start
                    ]
                    if row.get("sea")
                    else ["-p", "cage_target.motion:=sine", "-p", "cage_target.heave_period:=9.0"]
                )
                procs.append(
                    subprocess.Popen(
                        [
                            AUV,
                            "launch",
                            *sim,
                            "--only",
                            "depth_autopilot",
                            "cage_target",
                            "--mode",
                            mode,
                            *motion,
                        ],
                        env=env,
                        stdout=launch_out,
                        stderr=subprocess.STDOUT,
                        start_new_session=True,
                    )
                )
                ticks = []
            else:
                procs.append(
                    subprocess.Popen(
                        [AUV, "launch", *sim, "--only", "depth_autopilot", "--mode", mode],
                        env=env,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.STDOUT,
                        start_new_session=True,
                    )
                )
                source = ["--replay", str(sea_csv)] if row.get("sea") else ["--period", "9"]
                cage = subprocess.Popen(
                    [
                        sys.executable,
                        str(REPO / "tests" / "foreign_cage_node.py"),
                        "--clock",
                        clock,
                        "--rate",
                        str(row["rate_hz"]),
                        "--latency",
                        str(row.get("latency", 0.0)),
                        "--noise",
                        str(row.get("noise", 0.0)),
                        "--seed",
                        str(row.get("seed", 1)),
                        "--stop",
                        str(RECORD),
                        *source,
                        *(["--depth-only"] if row.get("depth_only") else []),
                    ],
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    start_new_session=True,
                )
                procs.append(cage)
                origin = float(cage.stdout.readline().rsplit("origin", 1)[1].split()[0])
                while "matched" not in cage.stdout.readline():
                    pass
                ticks = ["--wait-for-cage-ticks"] if clock == "sim" else []
            driver = subprocess.run(
                [
                    sys.executable,
                    str(REPO / "tests" / "foreign_vehicle.py"),
                    "--log",
                    str(log),
                    "--clock",
                    clock,
                    "--rate",
                    "100",
                    "--duration",
                    f"{DURATION:g}",
                    "--initial-depth",
                    f"{start_depth!r}",
                    "--wait-for-cage",
                    *ticks,
                ],
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert driver.returncode == 0, driver.stdout + driver.stderr
        finally:
            for proc in procs:
                os.killpg(proc.pid, signal.SIGINT)
            for proc in procs:
                proc.wait(20)
            launch_out.close()
        if row.get("own") and row.get("sea"):
            found = re.search(r"motion time 0 at clock (\d+) s", launch_log.read_text())
            assert found, launch_log.read_text()[-2000:]
            origin = float(found.group(1))
        data = np.genfromtxt(log, delimiter=",", names=True)
        diag = Path(f"{log}.diag").read_text().splitlines()
        events = sorted(
            {line.split("\t", 2)[2].split(":")[0] for line in diag if "\t0\t" not in line}
        )
        if events:
            print(f"  ({clock}, domain {domain}) warnings: {events}", flush=True)
    stamps = data["stamp"] * 1e-9
    t = stamps - stamps[0]
    window = (t >= 30.0) & (t <= 90.0)
    truth = np.asarray(heave(stamps[window] - origin)[0])
    return float(np.sqrt(np.mean((data["z"][window] - truth) ** 2)))


# -- the bound: optimal linear prediction given the true spectrum ----------------------
SEA = {"motion": "sea_state", "depth": 10.0, "sea_state": 4, "seed": 0}
BOUND_PAST = 40
"""samples (depth and rate each) the kriging predictor uses: 20 s at 2 Hz (30 s gains < 10 %)."""


def kriging_weights(
    horizon: float, noise: float, step: float = 0.5, count: int = BOUND_PAST
) -> np.ndarray:
    """Weights (2·count, 3): depth, rate and acceleration ``horizon`` s after the newest of
    ``count`` samples of depth and rate ``step`` s apart (newest first, depths before rates),
    Gaussian conditioning on the true cage-heave spectrum with white noise ``noise`` (m, m/s)."""
    conditions = make_motion(SEA, "bound").conditions
    peak = 2 * np.pi / conditions.modal_period
    omega = np.linspace(
        BAND_LOW * peak, BAND_HIGH * peak, 8001
    )  # the band auv_cage_target synthesises
    root = np.sqrt(
        np.abs(conditions.cage_rao(omega)) ** 2
        * conditions.wave_density(omega)
        * (omega[1] - omega[0])
    )

    def features(
        order: int, t: np.ndarray
    ) -> np.ndarray:  # d^order/dt^order of Re Σ √(S Δω) ξ e^{iωt}
        return (
            root[:, None]
            * (1j * omega[:, None]) ** order
            * np.exp(1j * omega[:, None] * t[None, :])
        )

    past = -step * np.arange(count)
    observed = np.hstack([features(0, past), features(1, past)])
    gram = np.real(observed.conj().T @ observed) + noise**2 * np.eye(2 * count)
    query = np.hstack([features(d, np.array([horizon])) for d in range(3)])
    return np.linalg.solve(gram, np.real(observed.conj().T @ query))


class KrigingPredictor(CagePredictor):
    """The cage predictor with its estimate replaced by kriging on the true spectrum (regular
    2 Hz stamps, the sea's mean depth known); the true cage until BOUND_PAST samples (20 s: a
    switch from another estimate would leave a transient in the 30–90 s window)."""

    def __init__(self, noise: float) -> None:
        super().__init__(measured=DESIGN.cage_measured, depth_noise=DESIGN.cage_depth_noise)
        self.noise, self.weights = noise, {}
        self.motion = make_motion(SEA, "bound")

    def at(self, stamp_ns: int, depth_offset: float = 0.0) -> ReferenceSignal:
        if self.held_depth is not None or not self.has_sample:
            return super().at(stamp_ns, depth_offset)
        if self.times.size < BOUND_PAST:
            true = self.motion.sample(stamp_ns * 1e-9)
            return ReferenceSignal(
                np.asarray(true.depth + depth_offset),
                np.asarray(true.heave_rate),
                np.asarray(true.heave_acceleration),
            )
        horizon = round(stamp_ns * 1e-9 - float(self.times[-1]), 2)
        if horizon not in self.weights:
            self.weights[horizon] = kriging_weights(horizon, self.noise)
        mean = SEA["depth"]
        observed = np.concatenate(
            [self.depths[::-1][:BOUND_PAST] - mean, self.rates[::-1][:BOUND_PAST]]
        )
        depth, rate, acceleration = observed @ self.weights[horizon]
        return ReferenceSignal(
            np.asarray(depth + mean + depth_offset), np.asarray(rate), np.asarray(acceleration)
        )


def reference_error(
    predictor: CagePredictor, samples: list, motion, duration: float = DURATION
) -> list[float]:
    """RMS error of the predictor's estimate (depth m, rate m/s, acceleration m/s²) at the
    100 Hz control steps over 30–90 s, the samples delivered at their arrival."""
    times = np.arange(int(round(duration / 0.01)) + 1) * 0.01
    estimate = np.full((times.size, 3), np.nan)
    i = 0
    for k, t in enumerate(times):
        while i < len(samples) and samples[i][0] <= round(t * 1e9):
            arrival, stamp, depth, rate = samples[i]
            predictor.update(stamp, depth, rate, received_ns=arrival)
            i += 1
        if predictor.has_sample:
            r = predictor.at(int(round(t * 1e9)))
            estimate[k] = float(r.depth), float(r.rate), float(r.acceleration)
    truth = motion.sample(times)
    error = estimate - np.column_stack([truth.depth, truth.heave_rate, truth.heave_acceleration])
    window = (times >= 30.0) & (times <= 90.0)
    return [round(float(np.sqrt(np.mean(e**2))), 6) for e in error[window].T]


def bound_job(noise: float) -> dict[str, object]:
    """The kriging bound and the shipped predictor on the sea-state record's 2 Hz samples 0.5 s
    late with ``noise`` m of depth noise: closed loop (LQ) and reference error."""
    motion = make_motion(SEA, "bound")
    heave = RecordedHeave(motion, DURATION + 5)  # (test_cage_predictor's sea-state record)
    samples = ForeignSampler(2.0, latency=0.5, noise=noise).samples(heave, DURATION + 5)
    regularised = max(noise, 1e-5)  # noise-free: 10 µm keeps the conditioning
    out: dict[str, object] = {}
    for name, make in (
        ("kriging on the true spectrum", lambda: KrigingPredictor(regularised)),
        (
            "shipped predictor",
            lambda: CagePredictor(
                measured=DESIGN.cage_measured, depth_noise=DESIGN.cage_depth_noise
            ),
        ),
    ):
        rms, _ = closed_loop("lq_servo", heave, samples, estimator=make())
        out[name] = {
            "closed loop lq_servo m": round(rms, 5),
            "reference error depth m, rate m/s, accel m/s2": reference_error(
                make(), samples, motion
            ),
        }
        print(f"noise {noise:g} m, {name}: {out[name]}", flush=True)
    return out


def bound(out: Path) -> int:
    """Measure the sea-state row's bound at four noise levels and add it to ``out`` (JSON)."""
    noises = (0.0, 1e-4, 3e-4, 1e-3)
    with ProcessPoolExecutor(len(noises)) as pool:
        figures = dict(zip((f"noise {n:g} m" for n in noises), pool.map(bound_job, noises)))
    heave = RecordedHeave(make_motion(SEA, "bound"), DURATION + 5)
    own, _ = closed_loop("lq_servo", heave, ForeignSampler(100.0).samples(heave, DURATION + 5))
    figures["own cage, 100 Hz, lq_servo m"] = round(own, 5)
    print(json.dumps(figures, indent=2))
    previous = json.loads(out.read_text()) if out.exists() else {}
    previous["bound, sea state 4, 2 Hz, 0.5 s late"] = {
        "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        **figures,
    }
    out.write_text(json.dumps(previous, indent=2) + "\n")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clocks", nargs="*", default=["sim", "wall"], choices=["sim", "wall"])
    parser.add_argument("--rows", nargs="*", default=list(ROWS))
    parser.add_argument("--modes", nargs="*", default=["lq_servo", "smc"])
    parser.add_argument(
        "--lanes", type=int, default=2, help="graph runs at once (one ROS domain each)"
    )
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "cage_table.json"))
    parser.add_argument(
        "--bound", action="store_true", help="the sea-state row's bound (see the module docstring)"
    )
    args = parser.parse_args()
    if args.bound:
        return bound(Path(args.out))
    with tempfile.TemporaryDirectory() as tmp:
        sea_csv = Path(tmp) / "sea_state_4.csv"
        subprocess.run(
            [
                AUV,
                "cage",
                "--motion",
                "sea_state",
                "--sea-state",
                "4",
                "--depth",
                "10",
                "--seed",
                "0",
                "--duration",
                str(DURATION + 40),
                "--rate",
                "100",
                "--no-plot",
                "--out",
                tmp,
            ],
            check=True,
            capture_output=True,
        )
        produced = sorted(Path(tmp).glob("*.csv"))[0]
        produced.rename(sea_csv)
        results: dict[str, dict[str, float]] = {}
        jobs = []
        for name in args.rows:
            row = ROWS[name]
            heave = ReplayHeave(str(sea_csv)) if row.get("sea") else SineHeave(period=9.0)
            for mode in args.modes:
                results.setdefault(name, {})[f"offline {mode}"] = round(
                    offline(row, mode, heave), 4
                )
                jobs += [(name, mode, clock, heave) for clock in args.clocks]
        domains: queue.Queue[int] = queue.Queue()
        for i in range(args.lanes):
            domains.put(230 + i)

        def run(name: str, mode: str, clock: str, heave) -> float:
            domain = domains.get()
            try:
                return graph(ROWS[name], mode, clock, heave, sea_csv, domain)
            finally:
                domains.put(domain)

        with ThreadPoolExecutor(args.lanes) as pool:
            futures = {
                (name, mode, clock): pool.submit(run, name, mode, clock, heave)
                for name, mode, clock, heave in jobs
            }
            for (name, mode, clock), future in futures.items():
                results[name][f"{clock} {mode}"] = round(future.result(), 4)
                print(
                    f"{name:48s} {clock:4s} {mode:8s} {results[name][f'{clock} {mode}']:.4f} m",
                    flush=True,
                )
    out = Path(args.out)
    kept = {
        k: v
        for k, v in (json.loads(out.read_text()) if out.exists() else {}).items()
        if k.startswith("bound")
    }
    out.write_text(
        json.dumps(
            {
                "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                "rms_30_90_s_m": results,
                **kept,
            },
            indent=2,
        )
        + "\n"
    )
    for name, figures in results.items():
        print(f"| {name} | " + " | ".join(f"{k} {v:.4f}" for k, v in figures.items()) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
