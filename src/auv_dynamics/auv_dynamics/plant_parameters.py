"""The parameter schema of the ``auv_plant`` node (no rclpy): one row per parameter."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from auv_dynamics.parameter_schema import ParameterSpec
from auv_dynamics.plant import MODEL_KINDS, PlantSettings

NOISE_NAMES = ("noise_std_q", "noise_std_theta", "noise_std_w", "noise_std_z")
"""The four noise parameters, in the state order [q, θ, w, z] of ``PlantSettings.noise_std``."""

PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "vehicle_file",
        "",
        "-",
        "vehicle YAML file (empty: config/vehicle.yaml); read at start",
        read_only=True,
        maps_to="VehicleModel (load_vehicle)",
    ),
    ParameterSpec(
        "rate_hz",
        100.0,
        "Hz",
        "integration and publication rate",
        1.0,
        1000.0,
        maps_to="PlantSettings.step_ns (1e9 / rate_hz)",
    ),
    ParameterSpec(
        "initial_depth",
        0.0,
        "m",
        "depth at t = 0 (down positive)",
        -10.0,
        6000.0,
        maps_to="PlantSettings.initial_state[3]",
    ),
    ParameterSpec(
        "initial_pitch",
        0.0,
        "rad",
        "pitch at t = 0 (nose-up positive)",
        -1.0,
        1.0,
        maps_to="PlantSettings.initial_state[1]",
    ),
    ParameterSpec(
        "model",
        "linear",
        "-",
        "truth model: linear (exact ZOH) or nonlinear (RK4)",
        choices=MODEL_KINDS,
        maps_to="PlantSettings.model_kind",
    ),
    *(
        ParameterSpec(
            name,
            0.0,
            unit,
            f"std of white measurement noise on {state}",
            0.0,
            10.0,
            maps_to=f"PlantSettings.noise_std[{i}]",
        )
        for i, (name, unit, state) in enumerate(
            zip(NOISE_NAMES, ("rad/s", "rad", "m/s", "m"), ("q", "theta", "w", "z"), strict=True)
        )
    ),
    ParameterSpec(
        "noise_seed",
        0,
        "-",
        "seed of the measurement noise",
        0,
        2**31 - 1,
        maps_to="PlantSettings.noise_seed",
    ),
    ParameterSpec(
        "heave_force",
        0.0,
        "heave-row units of MM·xdot",
        "constant heave force disturbance (residual buoyancy), down positive",
        -1000.0,
        1000.0,
        maps_to="PlantSettings.heave_force",
    ),
    ParameterSpec(
        "pitch_moment",
        0.0,
        "pitch-row units",
        "constant pitch moment disturbance (trim), nose-up positive",
        -1000.0,
        1000.0,
        maps_to="PlantSettings.pitch_moment",
    ),
    ParameterSpec(
        "lockstep",
        False,
        "-",
        "own /clock and advance only when the command for the last odometry arrived",
        read_only=True,
        maps_to="PlantNode.lockstep",
    ),
    ParameterSpec(
        "end_time",
        0.0,
        "s",
        "lockstep only: stop (exit 0) at this simulated time; 0 runs forever",
        0.0,
        1e7,
        maps_to="PlantNode.end_time",
    ),
    ParameterSpec(
        "resend_period",
        0.2,
        "s",
        "lockstep only: wall time between re-sends of an unanswered odometry",
        0.01,
        10.0,
        maps_to="PlantNode resend timer",
    ),
    ParameterSpec(
        "min_subscribers",
        1,
        "-",
        "lockstep only: odometry subscribers (autopilot, recorder) to wait for before step 0",
        0,
        100,
        maps_to="PlantNode start condition",
    ),
    ParameterSpec(
        "min_command_subscribers",
        0,
        "-",
        "lockstep only: subscribers of the plane command "
        "besides this node (a recorder) to wait for before step 0",
        0,
        100,
        maps_to="PlantNode start condition",
    ),
    ParameterSpec(
        "start_gate",
        (),
        "-",
        "lockstep only: further start conditions, each 'TOPIC=N' (N subscribers of TOPIC, "
        "e.g. a bridge's) to wait for before step 0",
        read_only=True,
        maps_to="PlantNode start condition",
    ),
    ParameterSpec(
        "truth_log",
        "",
        "-",
        "CSV file for the true state at every step (t,q,theta,w,z,delta,stamp; "
        "delta: the plane held over the step that ended at t; stamp: s, the header stamp "
        "of that step's odometry, the wall clock in real time); empty: none",
        read_only=True,
        maps_to="PlantNode truth log",
    ),
    ParameterSpec(
        "latency_log",
        "",
        "-",
        "CSV file: per odometry, the steady-clock time from its "
        "publication to the first command arriving after it (stamp_s,latency_s); empty: none",
        read_only=True,
        maps_to="PlantNode latency log",
    ),
)
"""Every parameter of ``auv_plant``, in declaration order."""


def plant_settings(values: Mapping[str, Any]) -> PlantSettings:
    """The :class:`PlantSettings` of a full set of ``auv_plant`` parameter values (``maps_to``)."""
    return PlantSettings(
        model_kind=values["model"],
        step_ns=int(round(1e9 / values["rate_hz"])),
        noise_std=tuple(float(values[n]) for n in NOISE_NAMES),
        noise_seed=int(values["noise_seed"]),
        heave_force=float(values["heave_force"]),
        pitch_moment=float(values["pitch_moment"]),
        initial_state=(0.0, float(values["initial_pitch"]), 0.0, float(values["initial_depth"])),
    )


def parse_start_gate(entries: tuple[str, ...] | list[str]) -> dict[str, int]:
    """The ``start_gate`` parameter as {topic: subscribers to wait for}.

    Parameters
    ----------
    entries : sequence of str
        ``"TOPIC=N"`` items, TOPIC an absolute topic name, N ≥ 0.

    Raises
    ------
    ValueError
        An item that is not ``/topic=N``, naming it.
    """
    gate: dict[str, int] = {}
    for entry in entries:
        topic, sep, count = entry.partition("=")
        if not sep or not topic.startswith("/") or not count.strip().isdigit():
            raise ValueError(
                f"start_gate: {entry!r} is not '/topic=N' (N subscribers to wait for)"
            )
        gate[topic.strip()] = int(count)
    return gate
