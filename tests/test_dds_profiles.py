"""The DDS profile a process gets (msg_tools.dds): loopback by default, generated for a cell across hosts.

Mostly pure logic: the selection from the environment, the profile's content as Fast DDS's XML parser
sees it (parsed with ElementTree), ROS_DISCOVERY_SERVER's syntax and bad values; two tests start real
processes (bad switches, and where Fast DDS's own log lines go: a participant on domain 240, which fails
before it opens a socket).
"""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from msg_tools import dds

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _profile(env: dict[str, str], **options) -> ET.Element:
    path = dds.apply_dds_profile(env, **options)
    assert path is not None and env["FASTDDS_DEFAULT_PROFILES_FILE"] == path
    return ET.fromstring(Path(path).read_text())


def _texts(root: ET.Element, xpath: str) -> list[str]:
    return [e.text for e in root.iterfind(xpath, NS)]


def test_default_is_the_shipped_loopback_profile_and_equals_its_generator():
    env: dict[str, str] = {}
    assert dds.apply_dds_profile(env) == dds.loopback_profile_path()
    assert Path(dds.loopback_profile_path()).read_text() == dds.profile_xml(dds.DdsSetup())
    root = _profile({})
    assert _texts(root, ".//p:interfaceWhiteList/p:address") == ["127.0.0.1"]
    assert _texts(root, ".//p:initialPeersList//p:address") == ["127.0.0.1"]
    assert _texts(root, ".//p:userTransports/p:transport_id") == ["silc_shm", "silc_udp"]
    assert root.find(".//p:discovery_config", NS) is None
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


def test_discovery_server_makes_a_super_client_bound_to_the_route_source_without_shm():
    env = {"ROS_DISCOVERY_SERVER": "127.0.0.1:11888", "SILC_DDS_SHM": "0"}
    root = _profile(env)
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] != dds.loopback_profile_path()
    assert _texts(root, ".//p:discoveryProtocol") == ["SUPER_CLIENT"]
    server = root.find(".//p:RemoteServer", NS)
    assert server.get("prefix") == "44.53.00.5f.45.50.52.4f.53.49.4d.41"     # fast-discovery-server -i 0
    assert _texts(server, ".//p:address") == ["127.0.0.1"] and _texts(server, ".//p:port") == ["11888"]
    assert _texts(root, ".//p:interfaceWhiteList/p:address") == ["127.0.0.1"]   # the route to 127.0.0.1
    assert _texts(root, ".//p:userTransports/p:transport_id") == ["silc_udp"]
    assert root.find(".//p:initialPeersList", NS) is None


def test_peers_list_every_host_and_bind_the_given_interface():
    # another host's profile, as `msg-tools dds-profile --interface` prints it (10.9.0.2 is not on this host)
    root = _profile({"SILC_DDS_PEERS": "10.9.0.1, 10.9.0.2,10.9.0.1", "SILC_DDS_INTERFACE": "10.9.0.2"},
                    check_address=False)
    assert _texts(root, ".//p:initialPeersList//p:address") == ["10.9.0.1", "10.9.0.2"]
    assert _texts(root, ".//p:interfaceWhiteList/p:address") == ["10.9.0.2"]
    assert _texts(root, ".//p:metatrafficUnicastLocatorList//p:address") == ["10.9.0.2"]


def test_own_profile_and_opt_out_are_respected():
    env = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/mine.xml", "ROS_DISCOVERY_SERVER": "10.0.0.1:1"}
    assert dds.apply_dds_profile(env) == "/etc/mine.xml"
    env = {"SILC_DDS_LOOPBACK": "0", "ROS_DISCOVERY_SERVER": "10.0.0.1:1"}
    assert dds.apply_dds_profile(env) is None and "FASTDDS_DEFAULT_PROFILES_FILE" not in env


@given(st.lists(st.one_of(st.none(), st.tuples(st.ip_addresses(v=4), st.integers(1, 65535))), min_size=1,
                max_size=6).filter(lambda xs: any(xs)))
def test_ros_discovery_server_positions_are_server_ids(entries):
    text = ";".join("" if e is None else f"{e[0]}:{e[1]}" for e in entries)
    servers = dds.parse_discovery_servers(text)
    expected = [(i, str(e[0]), e[1]) for i, e in enumerate(entries) if e is not None]
    assert [(s.server_id, s.address, s.port) for s in servers] == expected


def test_default_port_and_bad_values_name_the_variable():
    assert dds.parse_discovery_servers("127.0.0.1")[0].port == dds.DEFAULT_SERVER_PORT
    for bad in ("127.0.0.1:port", ";", "no-such-host.invalid:11811", "127.0.0.1:70000"):
        with pytest.raises(ValueError, match="ROS_DISCOVERY_SERVER|port"):
            dds.apply_dds_profile({"ROS_DISCOVERY_SERVER": bad})
    with pytest.raises(ValueError, match="SILC_DDS_INTERFACE"):
        dds.apply_dds_profile({"ROS_DISCOVERY_SERVER": "127.0.0.1", "SILC_DDS_INTERFACE": "nowhere.invalid"})


def test_a_process_refuses_an_address_that_is_not_this_hosts():
    """A profile bound to another host's address would start a process that discovers nothing and waits."""
    dds.check_local_address("127.0.0.1", "x")
    dds.check_local_address(dds.ANY, "x")
    env = {"SILC_DDS_PEERS": "127.0.0.1,192.0.2.7", "SILC_DDS_INTERFACE": "192.0.2.7"}   # TEST-NET-1
    with pytest.raises(ValueError, match="SILC_DDS_INTERFACE: 192.0.2.7 is not an address of this host"):
        dds.apply_dds_profile(dict(env))
    assert dds.apply_dds_profile(dict(env), check_address=False)            # dds-profile prints it all the same


@pytest.mark.process
def test_a_bad_switch_is_one_line_and_exit_2_for_every_entry_point():
    bad = {"ROS_DISCOVERY_SERVER": "no-such-host.invalid:11811"}
    for cmd in ([sys.executable, "-m", "msg_tools.cli", "list"],
                [sys.executable, "-m", "silc_ros.ros.printer_node"],
                [sys.executable, "-m", "msg_tools.cli", "discovery-server", "--address", "192.0.2.7"]):
        env = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "SILC_DDS", "FASTDDS", "FASTRTPS"))}
        done = subprocess.run(cmd, env={**env, **bad}, capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, (cmd, done)
        assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr, done.stderr
        assert "no-such-host.invalid" in done.stderr or "192.0.2.7 is not an address of this host" in done.stderr


def test_a_profile_inherited_from_a_parent_follows_the_switch():
    env: dict[str, str] = {}
    dds.apply_dds_profile(env)                     # a parent on loopback ...
    env["ROS_DISCOVERY_SERVER"] = "127.0.0.1:11888"
    root = _profile(env)                           # ... its child with the switch set is a super-client
    assert _texts(root, ".//p:discoveryProtocol") == ["SUPER_CLIENT"]
    generated = env["FASTDDS_DEFAULT_PROFILES_FILE"]
    del env["ROS_DISCOVERY_SERVER"]
    assert dds.apply_dds_profile(env) == dds.loopback_profile_path() != generated


def test_the_discovery_servers_own_profile_listens_and_sends_on_its_address():
    server = dds.DiscoveryServer(2, "10.9.0.3", 11900)
    root = ET.fromstring(dds.profile_xml(dds.DdsSetup("serve", "10.9.0.3", servers=(server,), shm=False)))
    assert _texts(root, ".//p:discoveryProtocol") == ["SERVER"]
    assert _texts(root, ".//p:rtps/p:prefix") == ["44.53.02.5f.45.50.52.4f.53.49.4d.41"]
    assert _texts(root, ".//p:metatrafficUnicastLocatorList//p:port") == ["11900"]
    assert _texts(root, ".//p:interfaceWhiteList/p:address") == ["10.9.0.3"]
    anywhere = dds.profile_xml(dds.DdsSetup("serve", dds.ANY, servers=(dds.DiscoveryServer(0, dds.ANY),)))
    assert "interfaceWhiteList" not in anywhere


@pytest.mark.process
def test_fast_dds_logs_on_stderr_and_leaves_stdout_to_the_tool():
    """Fast DDS's default log consumer writes to stdout; under the project's profile its lines go to stderr.

    A real participant on ROS domain 240 makes Fast DDS log "Calculated port number is too high". (The SHM
    variant of such a line, "Failed init_port ...: open_and_lock_file failed", once landed between the lines
    of a ``msg-tools lifecycle set`` in a test.) With the profile opted out, the same line is on stdout.
    """
    code = "import rclpy\nprint('tool output', flush=True)\nrclpy.init()\nrclpy.create_node('x')"
    base = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "SILC_DDS", "FASTDDS", "FASTRTPS"))}
    ours = dict(base, ROS_DOMAIN_ID="240")
    dds.apply_dds_profile(ours)
    done = subprocess.run([sys.executable, "-c", code], env=ours, capture_output=True, text=True, timeout=60)
    logged = "getMulticastPort"           # the function Fast DDS's logger names at the end of that line
    assert logged in done.stderr and "port number is too high" in done.stderr, done
    assert logged not in done.stdout and done.stdout.startswith("tool output\n"), done
    plain = subprocess.run([sys.executable, "-c", code], env=dict(base, ROS_DOMAIN_ID="240"),
                           capture_output=True, text=True, timeout=60)
    assert logged in plain.stdout, plain        # what the project's profile changes
    root = ET.fromstring(Path(dds.loopback_profile_path()).read_text())
    assert _texts(root, "p:log/p:consumer/p:class") == ["StdoutErrConsumer"]
