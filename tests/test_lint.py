"""Lint as a test: ruff (check and format, configured in pyproject.toml) finds the tree clean."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RUFF = [sys.executable, "-m", "ruff"]


@pytest.mark.parametrize(
    "command", [["check", "--no-fix"], ["format", "--check"]], ids=["check", "format"]
)
def test_ruff_finds_the_tree_clean(command):
    done = subprocess.run(
        [*RUFF, *command, "src", "tests", "benchmarks"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
