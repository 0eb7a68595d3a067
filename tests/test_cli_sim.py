"""`auv sim` (offline closed loop) as a user runs it: the CSV it writes is the simulation's, the
plane stays within the limit asked for, and a limit above the vehicle's is refused."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_bringup import cli
from auv_bringup.cli import main
from auv_cage_target.motions import FixedMotion
from auv_controllers.settings import load_settings
from auv_dynamics.model import load_vehicle
from auv_dynamics.plant import PlantSettings
from auv_sim.simulation import Scenario, simulate

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")


def read_sim(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def test_sim_csv_is_the_simulation_and_respects_the_plane_limit(tmp_path, capsys):
    assert (
        main(
            [
                "sim",
                "--reference",
                "step:10",
                "--duration",
                "40",
                "--plane-limit",
                "0.3",
                "--no-feedforward",
                "--autopilot",
                str(CONFIG_DIR / "autopilot_paper.yaml"),
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert "peak |plane| 0.300 rad" in capsys.readouterr().out
    data = read_sim(tmp_path / "sim.csv")
    assert len(data) == 4001 and data["t"][-1] == pytest.approx(40.0)
    assert np.abs(data["delta"]).max() == pytest.approx(0.3, abs=1e-12)
    assert np.abs(np.diff(data["delta"])).max() <= MODEL.plane_rate_limit * 0.01 + 1e-12
    settings = load_settings(CONFIG_DIR / "autopilot_paper.yaml").with_changes(
        feedforward=False, plane_limit=0.3
    )
    expected = simulate(Scenario(MODEL, settings, FixedMotion(10.0), 40.0, plant=PlantSettings()))
    np.testing.assert_array_equal(
        data["z"], expected.state[:, 3]
    )  # repr() in the CSV: exact floats
    assert abs(data["z"][-1] - 10.0) < 0.1  # the paper's LQ servo settles a 10 m step in ~25 s
    for name in ("response.png", "phase.png"):
        assert (tmp_path / name).stat().st_size > 10_000


@pytest.mark.parametrize("limit", ["0.9", "0", "-0.1"])
def test_sim_refuses_a_plane_limit_outside_the_vehicle(tmp_path, capsys, limit):
    assert (
        main(
            [
                "sim",
                "--reference",
                "step:10",
                "--duration",
                "5",
                "--plane-limit",
                limit,
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert (
        f"--plane-limit {float(limit)} rad: must be > 0 and at most the vehicle file's physical limit 0.4 rad"
        in err
    )
    assert not (tmp_path / "sim.csv").exists()


def test_the_command_list_is_each_commands_own_help():
    """``auv --help`` lists HELPS without importing the commands: each line is its module's HELP."""
    assert set(cli.HELPS) == set(cli.COMMANDS)
    for name in cli.COMMANDS:
        assert cli.HELPS[name] == cli.load_command(name).HELP, name
