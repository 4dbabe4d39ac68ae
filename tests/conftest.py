"""Shared fixtures: every test graph gets its own ROS_DOMAIN_ID and the loopback DDS profile."""
from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import random
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from msg_tools.dds import apply_loopback_profile  # noqa: E402

# Domain ids 1..200 keep every RTPS port below 65535. A random start per pytest process plus a counter
# spreads the graphs; a lock file per domain (flock, released when the graph's test ends or its process
# dies) makes sure no two graphs on this machine share a domain, even across concurrent pytest runs.
_DOMAINS = itertools.count(random.SystemRandom().randrange(200))
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "silc-ros-test-domains"


def next_domain_id() -> int:
    return 1 + next(_DOMAINS) % 200


@contextlib.contextmanager
def claimed_domain():
    """A ROS_DOMAIN_ID that no other test graph on this machine holds, for the duration of the block."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    for _ in range(400):
        domain = next_domain_id()
        fd = os.open(DOMAIN_LOCKS / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        try:
            yield domain
        finally:
            os.close(fd)
        return
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..200: too many test graphs at once on this machine")


def graph_env(domain: int, log_dir: Path) -> dict[str, str]:
    """Environment for the subprocesses of one test graph: its domain, loopback DDS, the repository importable."""
    env = dict(os.environ)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    for name in ("ROS_DISCOVERY_SERVER", "SILC_DDS_PEERS", "SILC_DDS_INTERFACE", "SILC_DDS_SHM"):
        env.pop(name, None)          # the multi-host switch of the caller's shell: a test graph is on loopback
    apply_loopback_profile(env)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env["ROS_LOG_DIR"] = str(log_dir)
    return env


@pytest.fixture
def ros_env(tmp_path):
    """Environment for subprocesses of one test graph: own domain, loopback DDS, repo importable."""
    with claimed_domain() as domain:
        yield graph_env(domain, tmp_path / "ros_log")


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


def pytest_configure(config):
    config.addinivalue_line("markers", "dds: starts real processes talking DDS (slow; `-m 'not dds'` leaves them out)")
