"""``auv design``: the designs computed from the vehicle file, as JSON or a table."""

from __future__ import annotations

import argparse
import json
from typing import Any

import control
import numpy as np

from auv_controllers.design import design_lq, design_smc, transmission_zeros
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.states import STATE_NAMES, State
from auv_ros.paths import config_file

HELP = "print the open-loop analysis and the LQ / SMC designs (paper section 4)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON object instead of a table")
    parser.add_argument("--vehicle", help="vehicle file (default config/vehicle.yaml)")
    parser.add_argument(
        "--autopilot", help="design file (default config/autopilot_paper.yaml: the paper's table)"
    )


def _pairs(values: np.ndarray) -> list[list[float]]:
    values = np.asarray(values, dtype=complex)
    order = np.lexsort((values.imag, values.real))
    return [[float(v.real), float(v.imag)] for v in values[order]]


def design_report(vehicle_path: str, autopilot_path: str) -> dict[str, Any]:
    """Everything ``auv design --json`` prints."""
    model = load_vehicle(vehicle_path)
    settings = load_settings(autopilot_path)
    lq = design_lq(model, settings.rho)
    smc = design_smc(model, settings.smc_poles, settings.source)
    closed = control.ss(
        model.A - np.outer(model.B, lq.gain),
        model.B[:, None] * lq.gain[State.Z],
        np.eye(4)[[State.Z]],
        0.0,
    )
    info = control.step_info(closed, SettlingTimeThreshold=0.02)
    named = lambda v: {name: float(x) for name, x in zip(STATE_NAMES, v)}  # noqa: E731
    return {
        "vehicle_file": vehicle_path,
        "autopilot_file": autopilot_path,
        "state_names": list(STATE_NAMES),
        "A": model.A.tolist(),
        "B": model.B.tolist(),
        "open_loop_poles": _pairs(np.linalg.eigvals(model.A)),
        "transmission_zeros": _pairs(transmission_zeros(model)),
        "lq": {
            "rho": lq.rho,
            "gain": named(lq.gain),
            "closed_loop_poles": _pairs(lq.closed_loop_poles),
            "step_10m": {
                "overshoot_pct": float(info["Overshoot"]),
                "settling_time_s": float(info["SettlingTime"]),
                "peak_plane_rad": float(abs(lq.gain[State.Z]) * 10.0),
                "note": "linear closed loop, no plane limit, 2 % band (python-control step_info)",
            },
        },
        "smc": {
            "poles": _pairs(smc.poles),
            "gain": named(smc.gain),
            "sliding_surface": named(smc.surface),
            "surface_input_gain": smc.surface_input_gain,
            "eta": settings.smc_eta,
            "boundary_layer": settings.smc_boundary_layer,
            "closed_loop_poles": _pairs(smc.closed_loop_poles),
        },
    }


def _table(report: dict[str, Any]) -> str:
    """The human-readable form of :func:`design_report` that ``auv design`` prints."""

    def complex_list(pairs) -> str:
        """``(re, im)`` pairs as ``a, b+cj``."""
        return ", ".join(f"{re:.5g}" + (f"{im:+.5g}j" if im else "") for re, im in pairs)

    def named_values(values: dict) -> str:
        """``{name: value}`` as ``name=value  …``."""
        return "  ".join(f"{k}={v:.5g}" for k, v in values.items())

    lq, smc = report["lq"], report["smc"]
    step = lq["step_10m"]
    lines = [
        f"vehicle: {report['vehicle_file']}   design: {report['autopilot_file']}",
        f"states: {report['state_names']}",
        f"open-loop poles    : {complex_list(report['open_loop_poles'])}",
        f"zeros delta -> z   : {complex_list(report['transmission_zeros'])}",
        f"LQ  rho={lq['rho']:g}   G: {named_values(lq['gain'])}",
        f"    closed loop    : {complex_list(lq['closed_loop_poles'])}",
        f"    10 m step      : overshoot {step['overshoot_pct']:.2f} %, settling {step['settling_time_s']:.2f} s, "
        f"peak plane {step['peak_plane_rad']:.3f} rad",
        f"SMC poles          : {complex_list(smc['poles'])}",
        f"    k: {named_values(smc['gain'])}",
        f"    s: {named_values(smc['sliding_surface'])}   s'B={smc['surface_input_gain']:.5g}",
        f"    eta={smc['eta']:g}  phi={smc['boundary_layer']:g}",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    report = design_report(
        str(args.vehicle or config_file("vehicle.yaml")),
        str(args.autopilot or config_file("autopilot_paper.yaml")),
    )
    print(json.dumps(report, indent=2) if args.json else _table(report))
    return 0
