"""``auv montecarlo``: options, summary.json and figures, progress bar (no ROS)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from auv_bringup import cmd_montecarlo as cli
from auv_bringup.cli import main as auv_main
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
