"""The Fast DDS profile `auv launch` and `auv run` give the graph (config/fastdds_graph.xml):
set only where the user chose none, and both shipped profiles load without an XML error."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import CONFIG_DIR

from auv_bringup.launcher import graph_environment
from auv_bringup.runner import DDS_PROFILE, set_dds_profile

PROFILE = str(CONFIG_DIR / DDS_PROFILE)


@pytest.mark.parametrize("rmw", [None, "", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"])
def test_the_shipped_profile_is_set_where_none_is_chosen(tmp_path, rmw):
    env: dict[str, str] = {} if rmw is None else {"RMW_IMPLEMENTATION": rmw}
    set_dds_profile(env, cwd=tmp_path)
    assert env.pop("FASTRTPS_DEFAULT_PROFILES_FILE") == PROFILE
    assert env == ({} if rmw is None else {"RMW_IMPLEMENTATION": rmw})


@pytest.mark.parametrize(
    "env",
    [
        {"FASTRTPS_DEFAULT_PROFILES_FILE": "/site/dds.xml"},
        {"FASTDDS_DEFAULT_PROFILES_FILE": "/site/dds.xml"},
        {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"},
    ],
)
def test_a_users_choice_is_kept(tmp_path, env):
    chosen = dict(env)
    set_dds_profile(chosen, cwd=tmp_path)
    assert chosen == env


def test_a_default_profile_in_the_working_directory_is_kept(tmp_path):
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<profiles/>")
    env: dict[str, str] = {}
    set_dds_profile(env, cwd=tmp_path)
    assert env == {}


def test_the_launchers_children_get_it(monkeypatch, tmp_path):
    for name in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    assert graph_environment()["FASTRTPS_DEFAULT_PROFILES_FILE"] == PROFILE


@pytest.mark.parametrize("name", [DDS_PROFILE, "fastdds_udp.xml"])
def test_the_shipped_profiles_load_without_an_xml_error(ros_env, name):
    """Fast DDS reports a bad element on stderr and then ignores the whole file."""
    env = dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(CONFIG_DIR / name))
    script = (
        "import rclpy; rclpy.init(); rclpy.create_node('probe').destroy_node(); rclpy.shutdown()"
    )
    run = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 0, run.stderr
    assert "XMLPARSER" not in run.stderr + run.stdout, run.stderr
