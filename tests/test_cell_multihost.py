"""A cell across hosts: three Linux network namespaces on a veth bridge stand in for three machines.

Host A runs the printer, host B the controller, host C the Fast DDS discovery server, the supervisor
and the recorder (``silc-cell --nodes ... --discovery-server 10.x.0.3:11811 --no-shm`` on each: the
data cross the veth network, as between machines). Two cells (ROS namespaces ``/cell1`` and ``/cell2``, each
with its own run key) share the three hosts and the server; a single-host run of the first job runs
beside them on loopback. One set of namespaces serves every check (module-scoped ``farm``):

* host C's bag equals the single-host bag of the same job and seed (maps and scans bit for bit) and
  lacks no message;
* no socket of any node is bound outside its namespace's cell address (no 0.0.0.0, no loopback); the
  discovery server listens on host C's cell address only;
* the controller SIGKILLed on host B mid-job is restarted there and the job completes, every layer
  printed exactly once (host A's durable print log);
* the second cell's bag is its own job, equal to ``simulate`` with its seed;
* unicast initial peers (``SILC_DDS_PEERS``, no server) connect a publisher on A to an echo on C.

Skips (saying why) where network namespaces cannot be created. Namespaces, links and processes are
removed in the fixture's finalizer, also when a check fails; every name carries a per-run tag.
"""
from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from conftest import claimed_domain, graph_env

from cell_processes import descendants, ipv4_hex, sample_sockets
from fault_helpers import GRID, CellRun, bag_missing, cell_args, print_log
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros.bag_record import merged_record

pytestmark = pytest.mark.dds

LAYERS = 25
KILL_AT = 8
SEEDS = {"cell1": 5, "cell2": 11}
PORT = 11811
HOSTS = {"a": ("printer",), "b": ("controller",), "c": ("supervisor", "recorder")}


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=20)


@dataclass
class Farm:
    """What the three hosts ran: the cells' runs per (cell, host), the reference run, sockets seen."""

    addresses: dict[str, str]
    netns: dict[str, str]
    env: dict[str, str]
    runs: dict[tuple[str, str], CellRun] = field(default_factory=dict)
    bags: dict[tuple[str, str], Path] = field(default_factory=dict)
    codes: dict[tuple[str, str], int | None] = field(default_factory=dict)
    reference: CellRun | None = None
    reference_bag: Path | None = None
    server: subprocess.Popen | None = None
    killed: list[int] = field(default_factory=list)
    host_of: dict[int, str] = field(default_factory=dict)
    sockets: dict[int, set] = field(default_factory=dict)

    def report(self, *keys: tuple[str, str]) -> str:
        return "\n".join(f"--- {k}: exit {self.codes.get(k)}\n{self.runs[k].stdout}\n{self.runs[k].stderr}"
                         for k in keys or self.runs)


def _namespaces(tag: str) -> tuple[dict[str, str], str, dict[str, str]]:
    """Create hosts a, b, c and a switch namespace holding the bridge; returns (netns per host, switch, address)."""
    subnet = f"10.{100 + int(tag[:2], 16) % 100}.{int(tag[2:4], 16)}"
    hosts = {h: f"silc{tag}{h}" for h in HOSTS}
    switch = f"silc{tag}s"
    addresses = {h: f"{subnet}.{i}" for i, h in enumerate(HOSTS, start=1)}
    _ip("netns", "add", switch)
    _ip("-n", switch, "link", "add", "br0", "type", "bridge")
    _ip("-n", switch, "link", "set", "br0", "up")
    for h, ns in hosts.items():
        _ip("netns", "add", ns)
        inner, outer = f"v{tag}{h}", f"w{tag}{h}"
        _ip("link", "add", inner, "type", "veth", "peer", "name", outer)
        _ip("link", "set", inner, "netns", ns)
        _ip("link", "set", outer, "netns", switch)
        _ip("-n", switch, "link", "set", outer, "master", "br0")
        _ip("-n", switch, "link", "set", outer, "up")
        _ip("-n", ns, "addr", "add", f"{addresses[h]}/24", "dev", inner)
        _ip("-n", ns, "link", "set", inner, "up")
        _ip("-n", ns, "link", "set", "lo", "up")
    return hosts, switch, addresses


def _remove_namespaces(names: list[str]) -> None:
    for ns in names:       # deleting a namespace destroys the veth ends (and the bridge) inside it
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)


def _can_create_namespaces() -> str:
    """Empty when this process may create network namespaces, else the reason it may not."""
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    probe = f"silcprobe{secrets.token_hex(3)}"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=20)
    if done.returncode != 0:
        return f"`ip netns add` fails here: {done.stderr.strip() or done.returncode} (needs root / CAP_SYS_ADMIN)"
    _remove_namespaces([probe])
    return ""


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    reason = _can_create_namespaces()
    if reason:
        pytest.skip(f"network namespaces cannot be created: {reason}")
    tag = secrets.token_hex(3)
    tmp = tmp_path_factory.mktemp("multihost")
    created: list[str] = []
    with claimed_domain() as domain:
        try:
            hosts, switch, addresses = _namespaces(tag)
        except subprocess.CalledProcessError as exc:
            _remove_namespaces([f"silc{tag}{h}" for h in HOSTS] + [f"silc{tag}s"])
            pytest.skip(f"network namespaces cannot be wired: {' '.join(exc.cmd)}: {exc.stderr.strip()}")
        created = [*hosts.values(), switch]
        farm = Farm(addresses, hosts, graph_env(domain, tmp / "ros_log"))
        runs = farm.runs
        stop = threading.Event()

        def cell_pids() -> set[int]:
            for (_cell, host), run in runs.items():
                for pid in descendants(run.proc.pid):
                    farm.host_of[pid] = host
            if farm.server is not None:
                farm.host_of[farm.server.pid] = "c"
            return set(farm.host_of)

        sampler = threading.Thread(target=sample_sockets, args=(cell_pids, farm.sockets, stop), daemon=True)
        try:
            base = farm.env
            server_log = (tmp / "discovery_server.log").open("w")
            farm.server = subprocess.Popen(
                ["ip", "netns", "exec", hosts["c"], sys.executable, "-m", "msg_tools.cli", "discovery-server",
                 "--address", addresses["c"], "--port", str(PORT)], env=base, stdout=server_log,
                stderr=subprocess.STDOUT, start_new_session=True)
            farm.reference_bag = tmp / "single_host"
            farm.reference = CellRun(base, *cell_args(farm.reference_bag, LAYERS, SEEDS["cell1"], "--namespace",
                                                      "cell1"))

            def kill_controller(run: CellRun, _line: str) -> None:
                if not farm.killed and run.layers_seen and run.layers_seen[-1] >= KILL_AT:
                    os.kill(runs[("cell1", "b")].pids["controller"], signal.SIGKILL)
                    farm.killed.append(run.layers_seen[-1])

            for cell, seed in SEEDS.items():
                env = dict(base, SILC_CELL_TOKEN=secrets.token_hex(32))      # one run key per cell
                extra = ["--namespace", cell] + (["--pace", "0.15"] if cell == "cell1" else [])
                for host in ("a", "b", "c"):          # serving hosts first: host C starts the job
                    bag = farm.bags[(cell, host)] = tmp / f"{cell}_{host}"
                    runs[(cell, host)] = CellRun(
                        env, *cell_args(bag, LAYERS, seed, *extra), "--layer-timeout", "5",
                        "--nodes", ",".join(HOSTS[host]), "--discovery-server", f"{addresses['c']}:{PORT}",
                        "--no-shm", prefix=("ip", "netns", "exec", hosts[host]),
                        on_line=kill_controller if (cell, host) == ("cell1", "c") else None)
            sampler.start()
            for cell in SEEDS:
                farm.codes[(cell, "c")] = runs[(cell, "c")].proc.wait(timeout=240)
            farm.codes[("reference", "")] = farm.reference.proc.wait(timeout=120)
            for cell in SEEDS:                        # the serving hosts stop on SIGINT, as an operator does
                for host in ("a", "b"):
                    if runs[(cell, host)].proc.poll() is None:
                        os.kill(runs[(cell, host)].proc.pid, signal.SIGINT)
            for cell in SEEDS:
                for host in ("a", "b"):
                    farm.codes[(cell, host)] = runs[(cell, host)].proc.wait(timeout=60)
            stop.set()
            sampler.join(timeout=10)
            yield farm
        finally:
            stop.set()
            for run in [*runs.values(), farm.reference]:
                if run is not None:
                    run.kill()
            if farm.server is not None:
                os.killpg(farm.server.pid, signal.SIGKILL)
                farm.server.wait(timeout=10)
            _remove_namespaces(created)


def _arrays_equal(a: dict[int, np.ndarray], b: dict[int, np.ndarray], what: str) -> None:
    assert sorted(a) == sorted(b), f"{what}: layers {sorted(a)} != {sorted(b)}"
    for layer in a:
        np.testing.assert_array_equal(a[layer], b[layer], err_msg=f"{what} {layer}")


def test_bag_on_host_c_equals_the_single_host_bag(farm):
    assert farm.codes[("reference", "")] == 0, farm.reference.stdout + farm.reference.stderr
    assert farm.codes[("cell1", "c")] == 0, farm.report(("cell1", "c"))
    multi, single = merged_record(farm.bags[("cell1", "c")], None), merged_record(farm.reference_bag, None)
    assert sorted(multi.scans) == list(range(LAYERS + 1)) and sorted(multi.maps) == list(range(1, LAYERS + 1))
    _arrays_equal(multi.maps, single.maps, "map")
    _arrays_equal(multi.scans, single.scans, "scan")
    assert bag_missing(farm.bags[("cell1", "c")], LAYERS, "cell1") == []
    assert multi.foreign == 0, "the other cell's messages reached this cell's bag"


def test_no_socket_outside_the_namespaces_cell_network(farm):
    server = farm.server.pid
    by_host: dict[str, set] = {h: set() for h in HOSTS}
    for pid, sockets in farm.sockets.items():
        if pid != server:
            by_host[farm.host_of[pid]] |= {(pid, *s) for s in sockets}
    for host, address in farm.addresses.items():
        processes = {pid for pid, *_ in by_host[host]}
        # host C: 2 supervisors, 2 recorders; A: 2 printers; B: 2 controllers and the restarted one
        assert len(processes) >= {"a": 2, "b": 3, "c": 4}[host], f"host {host}: sockets of {processes} only"
        outside = sorted(s for s in by_host[host] if s[1] not in ("udp", "tcp") or s[2] != ipv4_hex(address))
        assert not outside, f"host {host} ({address}): sockets bound elsewhere (pid, proto, hex address): {outside}"
    # the shipped discovery server listens on the cell address only; its one multicast-capable sending socket
    # stays on 0.0.0.0 whatever its profile says (inside host C's namespace: loopback and the cell link)
    sockets = farm.sockets.get(server, set())
    assert ("udp", f"{ipv4_hex(farm.addresses['c'])}") in {(proto, address) for proto, address in sockets}
    assert {address for _proto, address in sockets} <= {ipv4_hex(farm.addresses["c"]), "00000000"}, sockets


def test_controller_killed_on_host_b_restarts_there_and_the_job_completes_once(farm):
    assert farm.killed, f"the job ended before the kill:\n{farm.report(('cell1', 'c'))}"
    assert farm.codes[("cell1", "b")] == 0, farm.report(("cell1", "b"))
    b = farm.runs[("cell1", "b")]
    assert "controller_node killed by SIGKILL; restarting it" in b.stderr, farm.report(("cell1", "b"))
    assert "serving controller stopped" in b.stdout and "restarted controller 1x" in b.stdout
    log = print_log(farm.bags[("cell1", "a")])           # host A's durable print log
    assert sorted(log[:, 0].tolist()) == list(range(1, LAYERS + 1)), log[:, 0].tolist()
    assert len(set(log[:, 1].tolist())) == 1, "more than one printer process printed (only the controller was killed)"


def test_two_cells_on_three_hosts_do_not_interfere(farm):
    assert farm.codes[("cell2", "c")] == 0, farm.report(("cell2", "c"))
    assert farm.codes[("cell2", "a")] == 0 and farm.codes[("cell2", "b")] == 0, farm.report(("cell2", "a"),
                                                                                              ("cell2", "b"))
    record = merged_record(farm.bags[("cell2", "c")], None)
    assert record.namespace == "/cell2" and record.foreign == 0
    assert bag_missing(farm.bags[("cell2", "c")], LAYERS, "cell2") == []
    sim = simulate(preset("test4"), PrinterConfig(rows=GRID[0], cols=GRID[1], seed=SEEDS["cell2"]), LAYERS,
                   keep_maps=True)
    _arrays_equal(record.maps, {n: sim.pulse_widths_us[n - 1] for n in range(1, LAYERS + 1)}, "cell2 map")
    _arrays_equal({n: s for n, s in record.scans.items() if n > 0},
                  {n: sim.scans_nm[n - 1] for n in range(1, LAYERS + 1)}, "cell2 scan")
    log = print_log(farm.bags[("cell2", "a")])
    assert sorted(log[:, 0].tolist()) == list(range(1, LAYERS + 1))


def test_unicast_initial_peers_find_each_other_without_a_server(farm):
    """The other switch: SILC_DDS_PEERS (every host of the cell listed), no discovery server involved."""
    env = dict(farm.env, SILC_DDS_PEERS=",".join(farm.addresses.values()), SILC_DDS_SHM="0",
               ROS_DOMAIN_ID=str((int(farm.env["ROS_DOMAIN_ID"]) + 100) % 200 + 1))   # not the server's graph
    cli = [sys.executable, "-m", "msg_tools.cli"]
    pub = subprocess.Popen(["ip", "netns", "exec", farm.netns["a"], *cli, "pub", "/peers_check", "std_msgs/msg/String",
                            "data: from host A", "--rate", "5"], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        echo = subprocess.run(["ip", "netns", "exec", farm.netns["c"], *cli, "echo", "/peers_check", "--once",
                               "--timeout", "30"], env=env, capture_output=True, text=True, timeout=60)
    finally:
        os.killpg(pub.pid, signal.SIGKILL)
        pub.wait(timeout=10)
    assert echo.returncode == 0 and "data: from host A" in echo.stdout, echo.stdout + echo.stderr
