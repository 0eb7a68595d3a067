"""``make bench`` section ``mpc``: issue 18's table, the solve times, and condensed against sparse.

* ``table``: RMS depth error over 30–90 s of the offline simulation (the node's step code, own
  cage at 100 Hz) for the three heaves of the issue, in ``mpc``, ``lq_servo`` and ``smc``, with
  the default design (config/autopilot.yaml) and the paper's (config/autopilot_paper.yaml),
  beside the bound (:func:`auv_controllers.bound.periodic_bound`, 200 knots).
* ``solve``: the MPC's solve time at 100 Hz over those runs (``PlanePlanner.figures``: wall
  time of the whole step's QP update and solve, with the node's thread switch interval) and its
  CPU time (``time.thread_time``: what the solve costs without the other processes of the
  machine), median and p99, fallback counts.
* ``forms``: the same QP in condensed form (the one the autopilot uses: N plane knots as
  variables) and in sparse form (states and planes as variables, the dynamics as equality
  rows), OSQP with the same settings, on the same closed loop (linear plant, exact preview):
  variables, constraint rows, non-zeros, iterations and solve time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import osqp
from scipy import sparse

from auv_cage_target.motions import SineMotion
from auv_controllers.autopilot import DepthAutopilot
from auv_controllers.bound import periodic_bound
from auv_controllers.cage_predictor import CONTROL_SWITCH_INTERVAL
from auv_controllers.mpc import CondensedProblem, MpcSettings, PlanePlanner, first_order_hold
from auv_controllers.reference import zoh
from auv_controllers.settings import load_settings
from auv_dynamics.actuator import limit_plane
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import Plant, PlantSettings
from auv_dynamics.states import State
from auv_sim.simulation import run_loop

CASES = ((2.0, 8.0), (1.0, 6.0), (1.0, 8.0))


def _rms(time_s: np.ndarray, error: np.ndarray, start: float, end: float) -> float:
    selected = (time_s >= start - 1e-9) & (time_s <= end + 1e-9)
    return float(np.sqrt(np.mean(error[selected] ** 2)))


class _CpuTimed:
    """Wraps a planner to record the thread CPU time of each step's solve (the unconstrained
    optimum, and OSQP where a limit binds) and the iterations of each OSQP call."""

    def __init__(self, planner: PlanePlanner) -> None:
        self.cpu: list[float] = []
        self.iterations: list[int] = []
        solve, osqp_solve = planner.solve, planner.solver.solve

        def timed(*args, **kwargs):
            start = time.thread_time()
            move = solve(*args, **kwargs)
            self.cpu.append(time.thread_time() - start)
            return move

        def counted(**kwargs):
            result = osqp_solve(**kwargs)
            self.iterations.append(int(result.info.iter))
            return result

        planner.solve = timed
        planner.solver.solve = counted


def _stats(values_s: list[float]) -> dict:
    ms = np.asarray(values_s) * 1e3
    return {
        "median_ms": round(float(np.median(ms)), 4),
        "p99_ms": round(float(np.percentile(ms, 99)), 4),
        "max_ms": round(float(ms.max()), 3),
    }


def table(repo, duration: float) -> dict:
    default_switch = sys.getswitchinterval()
    sys.setswitchinterval(CONTROL_SWITCH_INTERVAL)  # as the autopilot node runs its steps
    try:
        return _table(repo, duration)
    finally:
        sys.setswitchinterval(default_switch)


def _table(repo, duration: float) -> dict:
    model = load_vehicle(repo / "src" / "auv_bringup" / "config" / "vehicle.yaml")
    rows = []
    solve: dict = {}
    for amplitude, period in CASES:
        bound = periodic_bound(
            model, amplitude, period, model.plane_limit, model.plane_rate_limit, knots=200
        )
        row = {
            "amplitude_m": amplitude,
            "period_s": period,
            "bound_m": round(bound.rms, 5),
            "exact_plane_rad": round(bound.exact_plane, 3),
        }
        for design in ("autopilot.yaml", "autopilot_paper.yaml"):
            settings = load_settings(repo / "src" / "auv_bringup" / "config" / design)
            for mode in ("mpc", "lq_servo", "smc"):
                plant = Plant(model, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
                autopilot = DepthAutopilot(model, settings.with_changes(mode=mode))
                cpu = None
                if mode == "mpc":
                    autopilot.planners_for(1)
                    cpu = _CpuTimed(autopilot.planners[0])
                start = time.perf_counter()
                result = run_loop(plant, autopilot, SineMotion(10.0, amplitude, period), duration)
                wall = time.perf_counter() - start
                rms = _rms(result.time, result.depth_error, 30.0, duration)
                row[f"{mode}[{design}]_m"] = round(rms, 5)
                if mode == "mpc":
                    figures = autopilot.mpc_figures()
                    row[f"mpc[{design}]_vs_bound"] = (
                        round(rms / bound.rms, 4) if bound.rms > 1e-6 else None
                    )
                    solve[f"{amplitude:g} m / {period:g} s [{design}]"] = {
                        **figures,
                        "cpu": _stats(cpu.cpu),
                        "osqp_calls": len(cpu.iterations),
                        "iterations_median": float(np.median(cpu.iterations))
                        if cpu.iterations
                        else 0.0,
                        "iterations_p99": float(np.percentile(cpu.iterations, 99))
                        if cpu.iterations
                        else 0.0,
                        "run_wall_s": round(wall, 2),
                        "steps": int(result.time.size),
                    }
        rows.append(row)
    return {"rows": rows, "solve": solve, "duration_s": duration}


class SparseForm:
    """The planner's QP with states as variables: v = [x₁ … x_N, δ₁ … δ_N], dynamics as equalities."""

    def __init__(
        self, model, control_step: float, settings: MpcSettings, limit: float, rate: float
    ) -> None:
        condensed = CondensedProblem(model, control_step, settings)
        self.n = n = condensed.n
        w = condensed.intervals
        phi0, gamma0 = zoh(model.A, model.B, int(round(control_step * 1e9)))
        phi, gamma_a, gamma_b = first_order_hold(model.A, model.B, settings.knot_step)
        self.phi0 = phi0
        c = np.zeros((1, 4))
        c[0, State.Z] = 1.0
        state_cost = sparse.kron(sparse.diags(2.0 * w), sparse.csc_matrix(c.T @ c))
        diff = sparse.eye(n) - sparse.eye(n, k=-1)
        plane_cost = 2.0 * (
            settings.plane_weight * sparse.diags(w)
            + settings.rate_weight * diff.T @ sparse.diags(1.0 / w) @ diff
        )
        hessian = sparse.block_diag([state_cost, plane_cost], format="csc")
        # equality rows: x₁ − Γ₀δ₁ = Φ₀x₀;  x_{j+1} − Φx_j − Γ_aδ_j − Γ_bδ_{j+1} = 0
        ax = sparse.eye(4 * n) - sparse.kron(sparse.eye(n, k=-1), sparse.csc_matrix(phi))
        au = sparse.lil_matrix((4 * n, n))
        au[0:4, 0] = -gamma0[:, None]
        for j in range(1, n):
            au[4 * j : 4 * j + 4, j - 1] = -gamma_a[:, None]
            au[4 * j : 4 * j + 4, j] = -gamma_b[:, None]
        dynamics = sparse.hstack([ax, au.tocsc()])
        bounds = sparse.hstack(
            [sparse.csc_matrix((2 * n, 4 * n)), sparse.vstack([sparse.eye(n), diff])]
        )
        self.constraints = sparse.vstack([dynamics, bounds], format="csc")
        self.rate_first = condensed.rate_weight_first
        self.rate_bound = rate * w
        self.limit = limit
        self.weights = w
        self.solver = osqp.OSQP()
        m = self.constraints.shape[0]
        self.lower, self.upper = np.zeros(m), np.zeros(m)
        self.solver.setup(
            sparse.triu(hessian, format="csc"),
            np.zeros(5 * n),
            self.constraints,
            self.lower,
            self.upper,
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=settings.eps,
            eps_rel=settings.eps,
            max_iter=settings.max_iter,
            time_limit=1e10,
            check_termination=5,
            adaptive_rho=True,
        )
        self.nnz = int(sparse.triu(hessian).nnz + self.constraints.nnz)
        self.shape = (5 * n, m)

    def solve(self, x0: np.ndarray, previous: float, reference: np.ndarray):
        n = self.n
        q = np.zeros(5 * n)
        q[State.Z : 4 * n : 4] = -2.0 * self.weights * reference
        q[4 * n] = -self.rate_first * previous
        self.lower[:4], self.upper[:4] = self.phi0 @ x0, self.phi0 @ x0
        rows = 4 * n
        self.lower[rows : rows + n], self.upper[rows : rows + n] = -self.limit, self.limit
        self.lower[rows + n :], self.upper[rows + n :] = -self.rate_bound, self.rate_bound
        self.lower[rows + n] += previous
        self.upper[rows + n] += previous
        self.solver.update(q=q, l=self.lower, u=self.upper)
        result = self.solver.solve(raise_error=False)
        return result.x[4 * n], result


def forms(repo, duration: float) -> dict:
    """Condensed against sparse on the 2 m / 8 s heave, linear plant, exact preview, full state."""
    model = load_vehicle(repo / "src" / "auv_bringup" / "config" / "vehicle.yaml")
    settings = MpcSettings(time_limit=0.0)
    step = 0.01
    out = {}
    for name in ("condensed", "condensed_osqp_every_step", "sparse"):
        planner = PlanePlanner(model, step, model.plane_limit, model.plane_rate_limit, settings)
        if name != "condensed":  # the forms compared as OSQP solves them: no unconstrained step
            planner.problem.feasible = lambda *_: False
        form = (
            SparseForm(model, step, settings, model.plane_limit, model.plane_rate_limit)
            if name == "sparse"
            else None
        )
        phi, gamma = zoh(model.A, model.B, int(round(step * 1e9)))
        x = np.array([0.0, 0.0, 0.0, 0.0])
        previous = 0.0
        walls, iterations, errors = [], [], []
        for k in range(int(round(duration / step))):
            t = k * step
            reference = 2.0 * np.sin(2 * np.pi * (t + planner.knot_times) / 8.0)
            start = time.perf_counter()
            if form is None:
                move = planner.solve(int(round(t * 1e9)), x, previous, 0.0, reference)
                iterations.append(0)
            else:
                move, result = form.solve(x, previous, reference)
                iterations.append(int(result.info.iter))
            walls.append(time.perf_counter() - start)
            errors.append(x[State.Z] - 2.0 * np.sin(2 * np.pi * t / 8.0))
            plane = float(
                limit_plane(
                    previous if move is None else move,
                    previous,
                    model.plane_limit,
                    model.plane_rate_limit,
                    step,
                )
            )
            x = phi @ x + gamma * plane
            previous = plane
        times = np.arange(len(errors)) * step
        if form is None:
            p = planner.problem
            shape, nnz = (p.n, 2 * p.n), int(sparse.triu(p.hessian).nnz + p.constraints.nnz)
        else:
            shape, nnz = form.shape, form.nnz
        out[name] = {
            "variables": shape[0],
            "constraint_rows": shape[1],
            "nonzeros_P_A": nnz,
            "solve": _stats(walls),
            "rms_30s_on_m": round(_rms(times, np.asarray(errors), 30.0, duration), 5),
        }
        if form is not None:
            out[name]["iterations_median"] = float(np.median(iterations))
    return out


def bench_mpc(repo, quick: bool) -> dict:
    """The ``mpc`` section of results.json."""
    duration = 40.0 if quick else 90.0
    return {"table": table(repo, duration), "forms": forms(repo, 40.0 if quick else 60.0)}


def markdown_rows(results: dict) -> list[str]:
    """Rows of the bench table for the ``mpc`` section."""
    lines = []
    for row in results["table"]["rows"]:
        case = f"{row['amplitude_m']:g} m / {row['period_s']:g} s"
        lines.append(
            f"| MPC {case} (default design), RMS 30–90 s | {row['mpc[autopilot.yaml]_m']:.4f} m "
            f"(LQ {row['lq_servo[autopilot.yaml]_m']:.4f}, SMC {row['smc[autopilot.yaml]_m']:.4f}) "
            f"| ≤ 1.1 × bound {row['bound_m']:.4f} m |"
        )
    for case, s in results["table"]["solve"].items():
        lines.append(
            f"| MPC solve {case} | wall median {s['mpc_solve_ms_median']:.3f} ms, p99 "
            f"{s['mpc_solve_ms_p99']:.3f} ms; CPU median {s['cpu']['median_ms']:.3f}, p99 "
            f"{s['cpu']['p99_ms']:.3f} ms; fallbacks {s['mpc_fallback_plan']} plan / "
            f"{s['mpc_fallback_lq']} LQ | median ≤ 1 ms, p99 ≤ 3 ms |"
        )
    for name, f in results["forms"].items():
        lines.append(
            f"| QP form {name}: {f['variables']} variables, {f['constraint_rows']} rows, "
            f"{f['nonzeros_P_A']} non-zeros | solve median {f['solve']['median_ms']:.3f} ms, p99 "
            f"{f['solve']['p99_ms']:.3f} ms | |"
        )
    return lines


def figure(repo, path, duration: float = 60.0) -> None:
    """docs figure: the 2 m / 8 s heave, the vehicle under LQ, SMC and MPC, the plane against its limits."""
    matplotlib.use("Agg")

    model = load_vehicle(repo / "src" / "auv_bringup" / "config" / "vehicle.yaml")
    settings = load_settings(repo / "src" / "auv_bringup" / "config" / "autopilot.yaml")
    fig, (ax_depth, ax_error, ax_plane) = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
    for mode, style in (
        ("lq_servo", "C0--"),
        ("smc", "C2"),
        ("mpc", "C3"),
    ):  # LQ dashed: SMC lies on it
        plant = Plant(model, PlantSettings(initial_state=(0.0, 0.0, 0.0, 10.0)))
        result = run_loop(
            plant,
            DepthAutopilot(model, settings.with_changes(mode=mode)),
            SineMotion(10.0, 2.0, 8.0),
            duration,
        )
        rms = _rms(result.time, result.depth_error, 30.0, duration)
        if mode == "lq_servo":
            ax_depth.plot(result.time, result.reference, "k", lw=1.5, label="cage")
        ax_depth.plot(
            result.time,
            result.state[:, 3],
            style,
            lw=1,
            label=f"{mode} (RMS {rms:.3f} m from 30 s)",
        )
        ax_error.plot(result.time, result.depth_error, style, lw=1, label=mode)
        ax_plane.plot(result.time, result.plane, style, lw=1, label=mode)
    for limit in (-model.plane_limit, model.plane_limit):
        ax_plane.axhline(limit, color="k", ls="--", lw=0.8)
    ax_error.set_ylim(-0.6, 0.6)
    ax_depth.invert_yaxis()
    ax_depth.set_ylabel("depth z, m (down)")
    ax_error.set_ylabel("z − z_cage, m")
    ax_plane.set_ylabel("plane δ, rad")
    ax_plane.set_xlabel("time, s")
    ax_depth.legend(loc="upper right", fontsize=8)
    ax_plane.legend(loc="upper right", fontsize=8)
    ax_depth.set_title("2 m / 8 s heave (needs 0.58 rad): |δ| ≤ 0.4 rad, |δ̇| ≤ 1 rad/s")
    for ax in (ax_depth, ax_error, ax_plane):
        ax.set_xlim(20.0, duration)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="the docs figure of mode mpc (docs/design.md)")
    parser.add_argument("--figure", default="docs/mpc_2m_8s.png")
    args = parser.parse_args()
    figure(Path(__file__).resolve().parents[1], args.figure)
