"""Shared fixtures: every test graph gets its own ROS_DOMAIN_ID and the loopback DDS profile."""
from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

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


# -- hypothesis: no per-example deadline ---------------------------------------------------------------
# A loaded 2-core machine can take seconds for an example that takes milliseconds at rest; a deadline would make
# the property tests time tests. They stay bounded by their example counts.
settings.register_profile("silc_ros", deadline=None)
settings.load_profile("silc_ros")


# -- markers and order ---------------------------------------------------------------------------------
GRAPH_FIXTURES = {"ros_env", "ros_domain"}
#: Reruns of a failed test of a DDS graph (pytest-rerunfailures).
DDS_RERUNS = 2


def pytest_collection_modifyitems(config, items):
    """Every test of a DDS graph is marked ``dds`` (by its fixtures); the suite starts with the long ones.

    ``make test`` hands the files to the workers in this order (``--dist loadfile --no-loadscope-reorder``):
    the DDS files (tens of seconds each) first and the fast ones last, to fill the gaps, so no worker starts
    a long file when the others are done. The sort is stable: files and tests keep their order within each
    class. (Without ``--no-loadscope-reorder`` xdist orders the files by their number of tests instead.)
    """
    for item in items:
        if GRAPH_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.dds)
        if item.get_closest_marker("dds") and not item.get_closest_marker("flaky"):
            # a known defect, not a cure: a DDS graph on 2 shared cores still misses its timing now and then
            # (the recorder flooded by a foreign publisher, a restarted node slow to come back); such a test
            # runs again, up to twice (pytest-rerunfailures), and the summary lists every rerun
            item.add_marker(pytest.mark.flaky(reruns=DDS_RERUNS))
    items.sort(key=lambda item: 0 if item.get_closest_marker("dds") else 1 if item.get_closest_marker("process") else 2)


def _refuse_processes(item):
    """Unless ``item`` is marked ``dds`` or ``process``: make ``subprocess.Popen`` fail, naming the marker to add
    (``make test-fast`` runs exactly the unmarked tests and promises they start none). Set around setup
    (module fixtures included), call and teardown; returns the undo."""
    if item.get_closest_marker("dds") or item.get_closest_marker("process"):
        return lambda: None
    original = subprocess.Popen.__init__

    def refuse(self, *args, **kwargs):
        raise AssertionError(f"{item.nodeid} starts a process: mark it @pytest.mark.process "
                             "(or dds if it starts a DDS graph); `make test-fast` leaves those out")
    subprocess.Popen.__init__ = refuse
    return lambda: setattr(subprocess.Popen, "__init__", original)


def _guard_hook():
    """A wrapper of one runtest phase (setup, call, teardown) that refuses processes to unmarked tests."""
    @pytest.hookimpl(wrapper=True)
    def hook(item):
        undo = _refuse_processes(item)
        try:
            return (yield)
        finally:
            undo()
    return hook


pytest_runtest_setup, pytest_runtest_call, pytest_runtest_teardown = _guard_hook(), _guard_hook(), _guard_hook()
