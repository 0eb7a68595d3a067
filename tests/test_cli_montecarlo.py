"""``auv montecarlo``: options, summary.json and figures, progress bar (no ROS)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from conftest import CONFIG_DIR

from auv_bringup import cmd_montecarlo as cli
from auv_bringup.cli import main as auv_main
from auv_cage_target.motions import make_motion
from auv_sim import montecarlo as mc


def test_cli_writes_summary_and_figures_whose_statistics_match(tmp_path, capsys):
    out = tmp_path / "mc"
    code = auv_main(
        [
            "montecarlo",
            "--runs",
            "40",
            "--mode",
            "both",
            "--duration",
            "20",
            "--settle",
            "5",
            "--reference",
            "sine:1:8",
            "--seed",
            "2",
            "--out",
            str(out),
            "--progress",
            "off",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "| lq_servo | rms_depth_error_m |" in printed and "| smc | unstable runs |" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["runs"] == 40 and summary["config"]["noise_std"] == list(
        mc.DEFAULT_NOISE
    )
    runs = np.load(out / "runs.npz")
    assert runs["factors"].shape == (40, 9)
    for mode in ("lq_servo", "smc"):
        table = summary["modes"][mode]
        stable = ~runs[f"{mode}.unstable"]
        assert table["unstable_fraction"] == pytest.approx(1 - stable.mean())
        for name in mc.METRICS:
            values = runs[f"{mode}.{name}"][stable]
            assert table[name]["median"] == pytest.approx(np.median(values))
            assert table[name]["p95"] == pytest.approx(np.quantile(values, 0.95))
            assert table[name]["worst"] == pytest.approx(values.max())
        assert 0 < table["rms_depth_error_m"]["median"] < 5
        assert (out / f"noisy_run_{mode}.png").stat().st_size > 20_000
    assert (out / "error_distribution.png").stat().st_size > 20_000


@pytest.mark.parametrize(
    "options, message",
    [
        (["--runs", "0"], "--runs"),
        (["--uncertainty", "1.5"], "--uncertainty"),
        (["--uncertainty", "-0.1"], "--uncertainty"),
        (["--noise", "0.1,0.2"], "--noise"),
        (["--noise", "a,b,c,d"], "--noise"),
        (["--noise", "0,0,-1,0"], "--noise"),
        (["--reference", "wave:3"], "--reference"),
        (["--settle", "100"], "--settle"),
        (["--duration", "0"], "--duration"),
    ],
)
def test_bad_options_give_clear_errors(tmp_path, capsys, options, message):
    code = auv_main(["montecarlo", "--runs", "2", "--out", str(tmp_path / "x"), *options])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "error" in err


def test_noise_option_parsing():
    assert cli.parse_noise("0") == (0.0, 0.0, 0.0, 0.0)
    assert cli.parse_noise("0.001,0.002,0.003,0.04") == (0.001, 0.002, 0.003, 0.04)


def test_progress_bar_draws_on_a_terminal_only():
    stream = io.StringIO()
    bar = cli.ProgressBar("x", stream=stream, enabled=True, width=10)
    bar(0.5)
    bar(1.0)
    assert "[#####.....]" in stream.getvalue() and "100.0 %" in stream.getvalue()
    quiet = io.StringIO()
    cli.ProgressBar("x", stream=quiet)(0.5)  # StringIO is not a terminal
    assert quiet.getvalue() == ""


def test_cli_corner_sweep(tmp_path, capsys):
    code = auv_main(
        [
            "montecarlo",
            "--draw",
            "corners",
            "--mode",
            "lq_servo",
            "--duration",
            "2",
            "--settle",
            "1",
            "--no-figures",
            "--progress",
            "off",
            "--out",
            str(tmp_path / "c"),
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary["config"]["runs"] == 1024 and summary["config"]["draw"] == "corners"
    assert summary["modes"]["lq_servo"]["runs"] == 1024
    assert summary["modes"]["lq_servo"]["rms_over_nominal"]["worst"] >= 1.0
    assert "beyond 2× nominal" in capsys.readouterr().out


def test_summary_splits_runs_by_plane_authority(tmp_path):
    code = auv_main(
        [
            "montecarlo",
            "--runs",
            "30",
            "--mode",
            "lq_servo",
            "--reference",
            "sine:1.2:8",
            "--duration",
            "20",
            "--settle",
            "10",
            "--no-figures",
            "--progress",
            "off",
            "--out",
            str(tmp_path / "a"),
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    split = summary["modes"]["lq_servo"]["authority"]
    runs = np.load(tmp_path / "a" / "runs.npz")
    required = runs["required_plane_rad"]
    assert split["with_margin"]["runs"] == int((required <= 0.8 * 0.4).sum())
    assert split["short_of_authority"]["runs"] == int((required > 0.4).sum())
    assert sum(split[k]["runs"] for k in ("with_margin", "near_limit", "short_of_authority")) == 30
    assert (
        split["short_of_authority"]["runs"] > 0
    )  # 1.2 m needs 0.35 rad nominally: some truths lack it


def test_sweep_runs_every_point_with_a_table_and_a_figure_per_axis(tmp_path, capsys):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("axes:\n  sea_state: [3, 4]\n  wave_heading: [180.0, 90.0]\n  seed: [1]\n")
    out = tmp_path / "s"
    options = ["--runs", "3", "--duration", "4", "--settle", "1", "--mode", "lq_servo"]
    options += ["--autopilot", str(CONFIG_DIR / "autopilot_paper.yaml"), "--depth", "12"]
    code = auv_main(
        ["montecarlo", "--sweep", str(sweep), *options, "--progress", "off", "--out", str(out)]
    )
    assert code == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "sweep.json").read_text())
    points = [row["point"] for row in summary["points"]]
    assert points == [
        {"sea_state": s, "wave_heading": h, "seed": 1} for s in (3, 4) for h in (180.0, 90.0)
    ]
    assert printed.count("| lq_servo |") == 4 and (out / "sweep.md").read_text() in printed + "\n"
    for axis in ("sea_state", "wave_heading", "seed"):
        assert (out / f"sweep_{axis}.png").stat().st_size > 10_000, axis
    # one point, recomputed by hand: the cage node's sea-state motion, the same study
    args = cli.argparse.Namespace(**{**vars(_parsed(options)), "seed": 1})
    motion = make_motion(
        {"motion": "sea_state", "sea_state": 4, "wave_heading": 90.0, "seed": 1, "depth": 12.0},
        "test",
    )
    study = cli.build_study(args, motion, float(motion.sample(0.0).depth))
    result = study.run_mode("lq_servo")
    expected = mc.summarize(result, study.run_nominal("lq_servo"))
    table = summary["points"][3]["modes"]["lq_servo"]
    for name in mc.METRICS:
        assert table[name] == expected[name], name
    assert table["rms_over_nominal"] == expected["rms_over_nominal"]


def _parsed(options: list[str]):
    parser = cli.argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser.parse_args([*options, "--out", "unused"])


@pytest.mark.parametrize(
    "text, message",
    [
        ("axes:\n  sea_state: [3, 9]\n", "key 'axes.sea_state[1]'"),
        ("axes:\n  wave_heading: [180, 400]\n", "key 'axes.wave_heading[1]'"),
        ("axes:\n  draw: [uniform, box]\n", "key 'axes.draw[1]': must be one of"),
        ("axes:\n  seed: [1, -2]\n", "got -2"),
        ("axes:\n  wind: [1]\n", "key 'axes.wind': unknown axis"),
        ("axes:\n  seed: []\n", "key 'axes.seed': must be a non-empty list"),
        ("sea_state: [3]\n", "key 'axes'"),
        ("axes: [\n", "not YAML"),
    ],
)
def test_bad_sweep_files_give_errors_naming_file_key_and_value(tmp_path, capsys, text, message):
    sweep = tmp_path / "bad.yaml"
    sweep.write_text(text)
    code = auv_main(["montecarlo", "--sweep", str(sweep), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2
    assert str(sweep) in err and message in err, err
    assert not (tmp_path / "x").exists()  # nothing ran


def test_sweep_of_the_ship_without_a_sea_state_needs_one(tmp_path, capsys):
    sweep = tmp_path / "ship.yaml"
    sweep.write_text("axes:\n  ship_speed: [0.0, 2.0]\n")
    code = auv_main(["montecarlo", "--sweep", str(sweep), "--out", str(tmp_path / "x")])
    assert code == 2 and "--reference sea_state:N" in capsys.readouterr().err
