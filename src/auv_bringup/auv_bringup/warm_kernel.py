"""Compile the Monte-Carlo kernel into numba's cache once, at ``make setup``.

The kernel (:mod:`auv_sim.kernel`) takes several seconds of LLVM to compile; its cache lives in
the venv. Without this, the first study in every process of a fresh install (each test worker,
each Dask worker) compiles it again, at the same time. A tiny study of the paper's design in
both modes, with a kept run, makes every signature the studies use.
"""

from __future__ import annotations

import time

from auv_cage_target.motions import SineMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_ros.paths import config_file
from auv_sim.kernel import sums_like_einsum
from auv_sim.montecarlo import DEFAULT_NOISE, Study, draw_truths


def main() -> int:
    if not sums_like_einsum():  # engine "auto" keeps numpy here: nothing to compile
        print("warm_kernel: numpy's einsum sums in another order here; the kernel is not used")
        return 0
    start = time.perf_counter()
    study = Study(
        load_vehicle(config_file("vehicle.yaml")),
        load_settings(config_file("autopilot_paper.yaml")),
        SineMotion(10.0, 1.0, 8.0),
        1.0,
        PlantSettings(noise_std=DEFAULT_NOISE, initial_state=(0.0, 0.0, 0.0, 10.0)),
        draw_truths(2, 0.2, 0),
        settle=0.5,
    )
    study.run_paired(["lq_servo", "smc"], keep_run=1, engine="kernel")
    print(f"warm_kernel: the Monte-Carlo kernel is compiled ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
