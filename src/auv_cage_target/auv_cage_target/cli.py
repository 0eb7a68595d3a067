"""``auv cage``: write a cage heave series (CSV + PNG) and the heave statistics per sea state.

Every node parameter of :data:`auv_cage_target.motions.PARAMETERS` is an option
(``--sea-state 4``, ``--seed 3``, ``--lever-arm -33.75`` …); ``--params-file`` reads a
``config/cage.yaml``-style file first.  Without ``--motion`` the motion is ``sea_state``.

Outputs in ``--out DIR``:

* ``cage_heave.csv``: ``time_s, depth_m, heave_rate_mps, heave_accel_mps2`` (depth NED,
  positive down) — replayable as it is with ``motion: replay``;
* ``cage_heave.png``: the depth time series and the heave spectrum (Welch estimate
  of the series, and for ``sea_state`` the response spectrum ``|H|²·S``);
* with ``--table``, ``sea_state_table.md``: significant heave and mean periods of
  the cage for sea states 2–5 with the same ship, tether and seed.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import welch

from auv_cage_target.motions import DEFAULTS, PARAMETERS, make_motion, sea_conditions
from auv_cage_target.sea_state import SeaStateMotion, heave_statistics
from auv_cage_target.spectrum import SEA_STATES
from auv_dynamics.config_values import load_yaml_mapping
from auv_dynamics.errors import ConfigError

HELP = "cage heave from a sea state (or any cage motion): CSV, PNG and per-sea-state table"
SOURCE = "auv cage"
TABLE_DURATION = 3.0 * 3600.0
"""s, length of the simulated series behind each row of ``--table`` (a standard 3-hour sea)."""


NODE_ONLY = ("publish_rate_hz", "lookahead_steps", "time_origin")
"""Parameters of the node's timing, not of the motion: no option here."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: one per node parameter, plus duration, output and table."""
    parser.add_argument("--duration", type=float, default=600.0, help="series length [s]")
    parser.add_argument("--start", type=float, default=0.0, help="first sample time [s]")
    parser.add_argument(
        "--rate",
        type=float,
        default=None,
        help="samples per second of the CSV [Hz] (default publish_rate_hz)",
    )
    parser.add_argument("--out", type=Path, default=Path("cage_out"), help="output directory")
    parser.add_argument(
        "--params-file",
        type=Path,
        default=None,
        help="YAML in ROS parameter form (config/cage.yaml) read before the options",
    )
    parser.add_argument(
        "--table",
        action="store_true",
        help="also compute the significant heave per sea state (2-5)",
    )
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")
    group = parser.add_argument_group(
        "cage parameters (as the node's; defaults: config/cage.yaml)"
    )
    for spec in PARAMETERS:
        if spec.name in NODE_ONLY:
            continue
        kwargs: dict[str, Any] = {
            "type": spec.kind,
            "default": None,
            "help": f"{spec.description} [{spec.unit}] (default {spec.default!r})",
        }
        if spec.choices is not None:
            kwargs["choices"] = list(spec.choices)
        group.add_argument("--" + spec.name.replace("_", "-"), dest=spec.name, **kwargs)


def parameters_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Defaults, overlaid by ``--params-file``, overlaid by the options given."""
    params: dict[str, Any] = dict(DEFAULTS)
    params["motion"] = "sea_state"
    if args.params_file is not None:
        params.update(_ros_parameters(load_yaml_mapping(args.params_file), str(args.params_file)))
    for spec in PARAMETERS:
        value = getattr(args, spec.name, None)
        if value is not None:
            params[spec.name] = value
    return params


def _ros_parameters(data: Mapping[str, Any], source: str) -> dict[str, Any]:
    for key in ("cage_target", "/**"):
        section = data.get(key)
        if isinstance(section, Mapping) and isinstance(section.get("ros__parameters"), Mapping):
            return dict(section["ros__parameters"])
    raise ConfigError(source, "cage_target.ros__parameters", "missing")


def run(args: argparse.Namespace) -> int:
    """Write the CSV, the PNG and optionally the sea-state table; print a summary."""
    params = parameters_from_args(args)
    motion = make_motion(params, SOURCE)
    rate = args.rate if args.rate is not None else float(params["publish_rate_hz"])
    if not (rate > 0.0 and args.duration > 0.0):
        raise ConfigError(SOURCE, "duration/rate", "must be > 0")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t = args.start + np.arange(int(round(args.duration * rate)) + 1) / rate
    sample = motion.sample(t)
    depth = np.asarray(sample.depth, dtype=float) + np.zeros_like(t)
    rate_z = np.asarray(sample.heave_rate, dtype=float) + np.zeros_like(t)
    accel = np.asarray(sample.heave_acceleration, dtype=float) + np.zeros_like(t)
    csv_path = out / "cage_heave.csv"
    np.savetxt(
        csv_path,
        np.column_stack([t, depth, rate_z, accel]),
        delimiter=",",
        header="time_s,depth_m,heave_rate_mps,heave_accel_mps2",
        comments="",
        fmt="%.9g",
    )
    stats = series_statistics(t, depth)
    print(f"motion {params['motion']}: {t.size} samples over {args.duration:g} s -> {csv_path}")
    print(
        f"  significant heave 4*std = {stats['significant_heave']:.3f} m, heave std "
        f"{stats['std']:.3f} m, rate std {np.std(rate_z):.3f} m/s, accel std {np.std(accel):.3f} m/s^2, "
        f"zero-crossing period {stats['zero_crossing_period']:.2f} s"
    )
    if params["motion"] == "sea_state":
        spectral = heave_statistics(sea_conditions(params, SOURCE))
        print(
            f"  spectral: 4*sqrt(m0) = {spectral.significant_heave:.3f} m, T1 = "
            f"{spectral.mean_period:.2f} s, Tz = {spectral.zero_crossing_period:.2f} s, rate std "
            f"{spectral.heave_rate_std:.3f} m/s, accel std {spectral.heave_acceleration_std:.3f} m/s^2"
        )
    if not args.no_plot:
        png = plot_series(t, depth, params, out / "cage_heave.png")
        print(f"  plot -> {png}")
    if args.table:
        table = sea_state_table(params)
        path = out / "sea_state_table.md"
        path.write_text(table + "\n")
        print(table)
        print(f"  table -> {path}")
    return 0


def series_statistics(t: np.ndarray, depth: np.ndarray) -> dict[str, float]:
    """4·std, std and mean zero-up-crossing period of the heave (depth minus its mean)."""
    heave = -(depth - np.mean(depth))  # up positive
    std = float(np.std(heave))
    ups = np.count_nonzero((heave[:-1] < 0.0) & (heave[1:] >= 0.0))
    period = float((t[-1] - t[0]) / ups) if ups else float("nan")
    return {"significant_heave": 4.0 * std, "std": std, "zero_crossing_period": period}


def sea_state_table(params: Mapping[str, Any], duration: float = TABLE_DURATION) -> str:
    """Markdown table of the cage heave per sea state (2–5) with the ship/tether/seed of ``params``.

    For each sea state: the spectral figures (``4√m0``, ``T1 = 2π m0/m1``,
    ``Tz = 2π√(m0/m2)``, ``√m2``) of the response spectrum ``|Htip·Tr|²·S`` by
    quadrature, and ``4·std`` and the up-crossing period of a simulated series of
    ``duration`` s sampled at 2 Hz with the given seed.
    """
    rows = [
        "| sea state | Hs (m) | T0 (s) | cage 4·√m0 (m) | cage std (m) | T1 (s) | Tz (s) | "
        "heave-rate std (m/s) | accel std (m/s²) | series 4·std (m) | series Tz (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    t = np.arange(0.0, duration, 0.5)
    for number, (hs, t0) in SEA_STATES.items():
        values = dict(params, motion="sea_state", sea_state=number)
        conditions = sea_conditions(values, SOURCE)
        spectral = heave_statistics(conditions)
        motion = SeaStateMotion(0.0, conditions, int(values["n_components"]), int(values["seed"]))
        series = series_statistics(t, np.asarray(motion.sample(t).depth))
        rows.append(
            f"| {number} | {hs:.2f} | {t0:.1f} | {spectral.significant_heave:.3f} | "
            f"{spectral.heave_std:.3f} | {spectral.mean_period:.2f} | "
            f"{spectral.zero_crossing_period:.2f} | {spectral.heave_rate_std:.3f} | "
            f"{spectral.heave_acceleration_std:.3f} | {series['significant_heave']:.3f} | "
            f"{series['zero_crossing_period']:.2f} |"
        )
    return "\n".join(rows)


def plot_series(t: np.ndarray, depth: np.ndarray, params: Mapping[str, Any], path: Path) -> Path:
    """PNG of the depth series and its spectrum (Welch), with ``|H|²S`` for a sea state."""
    import matplotlib  # noqa: PLC0415 (matplotlib only where a figure is drawn: 1 s of import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, (ax_t, ax_s) = plt.subplots(2, 1, figsize=(9.0, 7.0))
    ax_t.plot(t, depth, lw=0.8)
    ax_t.invert_yaxis()
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("cage depth (m, down)")
    ax_t.set_title(
        f"cage motion: {params['motion']}"
        + (
            f", sea state {params['sea_state']}, seed {params['seed']}"
            if params["motion"] == "sea_state"
            else ""
        )
    )
    ax_t.grid(True, alpha=0.3)
    fs = 1.0 / float(t[1] - t[0]) if t.size > 1 else 1.0
    heave = depth - np.mean(depth)
    if t.size >= 16 and np.std(heave) > 0.0:
        nperseg = int(min(t.size, max(16, round(128.0 * fs))))
        f, p = welch(heave, fs=fs, nperseg=nperseg)
        keep = (f > 0.0) & (2.0 * np.pi * f <= 3.0)
        ax_s.plot(
            2.0 * np.pi * f[keep], p[keep] / (2.0 * np.pi), label="series (Welch, 128 s segments)"
        )
    if params["motion"] == "sea_state":
        conditions = sea_conditions(params, SOURCE)
        omega = np.linspace(0.05, 4.0, 4000)
        density = np.abs(conditions.cage_rao(omega)) ** 2 * conditions.wave_density(omega)
        omega_e = conditions.encounter(omega)
        jacobian = np.abs(np.gradient(omega_e, omega))
        ok = (jacobian > 0.05) & (omega_e <= 3.0)
        ax_s.plot(omega_e[ok], density[ok] / jacobian[ok], "--", label="|H_tip·Tr|²·S (model)")
    ax_s.set_xlabel("encounter frequency ωe (rad/s)")
    ax_s.set_ylabel("heave spectrum (m²·s/rad)")
    ax_s.grid(True, alpha=0.3)
    ax_s.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
