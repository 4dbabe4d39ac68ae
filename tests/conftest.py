"""Shared fixtures: every test graph gets its own ROS_DOMAIN_ID and the loopback DDS profile."""
from __future__ import annotations

import itertools
import os
import random
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from msg_tools.dds import apply_loopback_profile  # noqa: E402

# Domain ids 1..200 keep every RTPS port below 65535. A random start per pytest
# process plus a counter keeps parallel runs (and tests within a run) apart.
_DOMAINS = itertools.count(random.SystemRandom().randrange(200))


def next_domain_id() -> int:
    return 1 + next(_DOMAINS) % 200


@pytest.fixture
def ros_env(tmp_path):
    """Environment for subprocesses of one test graph: own domain, loopback DDS, repo importable."""
    env = dict(os.environ)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    apply_loopback_profile(env)
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    return env


@pytest.fixture
def ros_domain(ros_env, monkeypatch):
    """Use a fresh domain in this test process too (for in-process rclpy nodes)."""
    for key in ("ROS_DOMAIN_ID", "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE",
                "RMW_IMPLEMENTATION", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    return int(ros_env["ROS_DOMAIN_ID"])


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile the numba kernels (printer deposition, constrained ADMM) once, here, before any test starts
    a node: the on-disk cache (``__pycache__`` of the repository's modules, which the nodes import too) is
    then filled, so no node compiles for seconds while a job waits for it (a fresh clone, CI, or a kernel
    source edited since the last run)."""
    from silc_ros.laws import admm_kernels
    from silc_ros.model import deposition
    deposition.warm_up()
    admm_kernels.warm_up()
