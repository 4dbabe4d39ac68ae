"""Select the Fast DDS profile of a process: loopback by default, one switch for a cell across hosts.

Every entry script (``msg-tools``, ``silc-cell``, the nodes) calls
:func:`apply_dds_profile` (also importable as ``apply_loopback_profile``) before
``rclpy.init``. It points Fast DDS at a profile chosen from the environment:

* **one host (default)**: the shipped ``msg_tools/data/fastdds_loopback.xml``,
  shared memory plus UDPv4 bound to 127.0.0.1, no builtin transports, unicast
  discovery to 127.0.0.1 (no multicast socket): no process opens a socket on an
  external interface;
* **several hosts, Fast DDS Discovery Server**: ``ROS_DISCOVERY_SERVER=HOST:PORT``
  (the standard variable; ``;``-separated, the position is the server id, as in
  ROS 2) makes every participant a super-client of those servers (it learns the
  whole graph, which the recorder's topic scan and the supervisor's graph checks
  need), UDPv4 bound to this host's address on the cell network, no multicast;
* **several hosts, unicast initial peers**: ``SILC_DDS_PEERS=ADDR,ADDR,...`` (every
  host of the cell, this one included) gives simple discovery by unicast to those
  addresses, UDPv4 bound to this host's address among them, no multicast.

This host's address is ``SILC_DDS_INTERFACE`` when set, else the source address of
the route to the first discovery server (or, with peers, the peer address that is
local). ``SILC_DDS_SHM=0`` turns the shared-memory transport off (then processes on
one host talk over UDP too). The multi-host profiles are generated
(:func:`profile_xml`) into ``<tmp>/silc-dds/<digest>.xml`` and selected through
``FASTDDS_DEFAULT_PROFILES_FILE``; ``msg-tools dds-profile`` prints the one in force.

Every profile sends Fast DDS's own log lines to stderr (:data:`LOG_XML`), and carries the
settings for 4 MB maps and scans: a shared-memory segment that holds several of them in flight
(:data:`SHM_SEGMENT_BYTES`), a UDP receive buffer of :data:`UDP_RECEIVE_BUFFER_BYTES`, and a
reliable writers' heartbeat every :data:`HEARTBEAT_PERIOD_NS` ns (Fast DDS defaults: 512 KiB, the OS's, 3 s: a lost
fragment of a large sample then stalled a layer for 3 s).

Opt-out: ``SILC_DDS_LOOPBACK=0`` leaves the environment exactly as it is; a
``FASTDDS_DEFAULT_PROFILES_FILE`` of your own is respected (one of this module's, inherited
from a parent process, is chosen again from the switch: :func:`is_own_profile`).
"""
from __future__ import annotations

import hashlib
import ipaddress
import os
import socket
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Mapping, MutableMapping
from xml.sax.saxutils import quoteattr

OPT_OUT_VARIABLE = "SILC_DDS_LOOPBACK"
PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
DISCOVERY_SERVER_VARIABLE = "ROS_DISCOVERY_SERVER"
PEERS_VARIABLE = "SILC_DDS_PEERS"
INTERFACE_VARIABLE = "SILC_DDS_INTERFACE"
SHM_VARIABLE = "SILC_DDS_SHM"
#: Default port of a discovery server (Fast DDS's, as ``ROS_DISCOVERY_SERVER`` assumes).
DEFAULT_SERVER_PORT = 11811
LOOPBACK = "127.0.0.1"
#: A discovery server's "every interface" (no interface white list then).
ANY = "0.0.0.0"
#: Shared-memory segment per participant: eight 4 MB samples in flight (Fast DDS default 512 KiB).
SHM_SEGMENT_BYTES = 32 * 1024 * 1024
#: Descriptors queued per shared-memory port (Fast DDS default 512).
SHM_PORT_QUEUE = 1024
#: UDP receive socket buffer, bytes (bounded by the kernel's net.core.rmem_max): the fragments of a 4 MB
#: sample fit while the reader catches up. The send buffer stays the default: Fast DDS piggybacks a
#: heartbeat on data once per send-buffer's worth of bytes, so a 4 MB send buffer would leave small samples'
#: acknowledgements to the periodic heartbeat (``msg-tools play`` at ~80 instead of ~1300 msg/s, measured).
UDP_RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
#: Heartbeat period of reliable writers: how soon a lost fragment is repaired (Fast DDS default 3 s).
HEARTBEAT_PERIOD_NS = 100_000_000
#: Participant ids probed on every initial peer (Fast DDS default 4: too few for a cell plus tools).
MAX_INITIAL_PEERS_RANGE = 32
#: Fast DDS's log: every entry to stderr (its default consumer writes them to stdout, between a tool's own lines,
#: e.g. a shared-memory port it could not lock and replaced). Read by Fast DDS 2.14 from the profile file that
#: ``FASTRTPS_DEFAULT_PROFILES_FILE`` names.
LOG_XML = ("  <log>\n"
           "    <use_default>FALSE</use_default>\n"
           "    <consumer>\n"
           "      <class>StdoutErrConsumer</class>\n"
           "      <property><name>stderr_threshold</name><value>Log::Kind::Info</value></property>\n"
           "    </consumer>\n"
           "  </log>\n")


def _false(value: str | None) -> bool:
    return (value or "").strip().lower() in ("0", "false", "no", "off")


@dataclass(frozen=True)
class DiscoveryServer:
    """One entry of ``ROS_DISCOVERY_SERVER``: its id (position in the list), IPv4 address and port."""

    server_id: int
    address: str
    port: int = DEFAULT_SERVER_PORT

    def __post_init__(self) -> None:
        if not 0 <= self.server_id <= 255:
            raise ValueError(f"discovery server id {self.server_id} is not in 0..255")
        ipaddress.IPv4Address(self.address)
        if not 0 < self.port < 65536:
            raise ValueError(f"discovery server port {self.port} is not in 1..65535")

    @property
    def prefix(self) -> str:
        """The GUID prefix Fast DDS gives server ``server_id`` (``fast-discovery-server -i ID``)."""
        return f"44.53.{self.server_id:02x}.5f.45.50.52.4f.53.49.4d.41"


@dataclass(frozen=True)
class DdsSetup:
    """What a profile says: ``mode`` ``loopback``, ``server`` (a client of discovery servers), ``peers`` or
    ``serve`` (the discovery server ``servers[0]`` itself), this host's address, transports."""

    mode: str = "loopback"
    address: str = LOOPBACK
    servers: tuple[DiscoveryServer, ...] = ()
    peers: tuple[str, ...] = ()
    shm: bool = True

    def __post_init__(self) -> None:
        if self.mode not in ("loopback", "server", "peers", "serve"):
            raise ValueError(f"unknown DDS mode {self.mode!r}")
        ipaddress.IPv4Address(self.address)
        if self.mode in ("server", "serve") and not self.servers:
            raise ValueError("a discovery-server profile needs at least one server")
        if self.mode == "peers" and not self.peers:
            raise ValueError("a unicast-peers profile needs at least one peer")
        for peer in self.peers:
            ipaddress.IPv4Address(peer)


def _resolve(host: str, what: str) -> str:
    host = host.strip()
    try:
        return str(ipaddress.IPv4Address(host))
    except ValueError:
        pass
    try:
        return socket.gethostbyname(host)
    except OSError:
        raise ValueError(f"{what}: cannot resolve {host!r} to an IPv4 address") from None


def parse_discovery_servers(text: str) -> tuple[DiscoveryServer, ...]:
    """``ROS_DISCOVERY_SERVER`` as ROS 2 defines it: ``HOST[:PORT]`` entries separated by ``;``, id = position.

    Empty entries keep their position (``";10.0.0.3:11811"`` is server 1). ``ValueError`` for a bad entry.
    """
    servers = []
    for index, item in enumerate(text.split(";")):
        item = item.strip()
        if not item:
            continue
        host, sep, port = item.rpartition(":") if ":" in item else (item, "", "")
        if sep and not port.isdigit():
            raise ValueError(f"{DISCOVERY_SERVER_VARIABLE}: {item!r} is not HOST:PORT")
        servers.append(DiscoveryServer(index, _resolve(host, DISCOVERY_SERVER_VARIABLE),
                                       int(port) if sep else DEFAULT_SERVER_PORT))
    if not servers:
        raise ValueError(f"{DISCOVERY_SERVER_VARIABLE} names no server")
    return tuple(servers)


def parse_peers(text: str) -> tuple[str, ...]:
    """``SILC_DDS_PEERS``: comma-separated host names or IPv4 addresses of every host of the cell."""
    peers = tuple(dict.fromkeys(_resolve(item, PEERS_VARIABLE) for item in text.split(",") if item.strip()))
    if not peers:
        raise ValueError(f"{PEERS_VARIABLE} names no peer")
    return peers


def route_source(address: str, port: int = DEFAULT_SERVER_PORT) -> str:
    """This host's source address towards ``address`` (a connected UDP socket; nothing is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect((address, port))
        except OSError as exc:
            raise ValueError(f"no route to {address}: {exc.strerror or exc}") from None
        return probe.getsockname()[0]


def check_local_address(address: str, what: str) -> None:
    """``ValueError`` unless this host can bind ``address`` (an address of one of its interfaces, or any).

    A profile bound to another host's address would leave the process without a working transport:
    it would start, discover nothing and wait.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((address, 0))
        except OSError as exc:
            raise ValueError(f"{what}: {address} is not an address of this host ({exc.strerror or exc}); "
                             "give this host's address on the cell network") from None


def dds_setup(env: Mapping[str, str]) -> DdsSetup:
    """The :class:`DdsSetup` the environment asks for (``ValueError`` with the variable at fault)."""
    shm = not _false(env.get(SHM_VARIABLE))
    given = env.get(INTERFACE_VARIABLE, "").strip()
    address = _resolve(given, INTERFACE_VARIABLE) if given else ""
    if env.get(DISCOVERY_SERVER_VARIABLE, "").strip():
        servers = parse_discovery_servers(env[DISCOVERY_SERVER_VARIABLE])
        return DdsSetup("server", address or route_source(servers[0].address, servers[0].port), servers=servers,
                        shm=shm)
    if env.get(PEERS_VARIABLE, "").strip():
        peers = parse_peers(env[PEERS_VARIABLE])
        if not address:
            local = [peer for peer in peers if route_source(peer) == peer]
            address = local[0] if local else route_source(peers[0])
        return DdsSetup("peers", address, peers=peers, shm=shm)
    return DdsSetup("loopback", address or LOOPBACK, shm=shm)


def _locator(address: str, port: int | None = None) -> str:
    port_xml = "" if port is None else f"<port>{port}</port>"
    return f"<locator><udpv4><address>{address}</address>{port_xml}</udpv4></locator>"


def profile_xml(setup: DdsSetup) -> str:
    """The Fast DDS XML profile of ``setup`` (participant, transports, reliable writers' timing)."""
    what = {"loopback": "every participant on this host: UDPv4 bound to 127.0.0.1, discovery by unicast to "
                        "127.0.0.1",
            "server": f"a cell across hosts: UDPv4 bound to {setup.address}, super-client of the Fast DDS "
                      "discovery server(s) below",
            "peers": f"a cell across hosts: UDPv4 bound to {setup.address}, discovery by unicast to the initial "
                     "peers below",
            "serve": f"the Fast DDS discovery server of a cell across hosts, UDPv4 bound to {setup.address}"
            }[setup.mode]
    shm = "shared memory and UDPv4" if setup.shm else "UDPv4 only (no shared memory)"
    transports = []
    if setup.shm:
        transports.append(
            "    <transport_descriptor>\n"
            "      <transport_id>silc_shm</transport_id>\n"
            "      <type>SHM</type>\n"
            f"      <segment_size>{SHM_SEGMENT_BYTES}</segment_size>\n"
            f"      <port_queue_capacity>{SHM_PORT_QUEUE}</port_queue_capacity>\n"
            "    </transport_descriptor>\n")
    transports.append(
        "    <transport_descriptor>\n"
        "      <transport_id>silc_udp</transport_id>\n"
        "      <type>UDPv4</type>\n"
        f"      <receiveBufferSize>{UDP_RECEIVE_BUFFER_BYTES}</receiveBufferSize>\n"
        + ("" if setup.address == ANY else
           f"      <interfaceWhiteList><address>{setup.address}</address></interfaceWhiteList>\n")
        + f"      <maxInitialPeersRange>{MAX_INITIAL_PEERS_RANGE}</maxInitialPeersRange>\n"
        "    </transport_descriptor>\n")
    used = "".join(f"        <transport_id>{t}</transport_id>\n"
                   for t in (["silc_shm"] if setup.shm else []) + ["silc_udp"])
    own = _locator(setup.address)
    prefix = ""
    if setup.mode == "serve":
        server = setup.servers[0]
        prefix = f"      <prefix>{server.prefix}</prefix>\n"
        discovery = ("        <discovery_config>\n"
                     "          <discoveryProtocol>SERVER</discoveryProtocol>\n"
                     "        </discovery_config>\n")
        own, peers = _locator(server.address, server.port), ""
    elif setup.mode == "server":
        remote = "".join(
            f"            <RemoteServer prefix={quoteattr(s.prefix)}>\n"
            f"              <metatrafficUnicastLocatorList>{_locator(s.address, s.port)}"
            "</metatrafficUnicastLocatorList>\n"
            "            </RemoteServer>\n" for s in setup.servers)
        discovery = ("        <discovery_config>\n"
                     "          <discoveryProtocol>SUPER_CLIENT</discoveryProtocol>\n"
                     f"          <discoveryServersList>\n{remote}          </discoveryServersList>\n"
                     "        </discovery_config>\n")
        peers = ""
    else:
        discovery = ""
        targets = setup.peers if setup.mode == "peers" else (setup.address,)
        peers = "".join(f"          {_locator(p)}\n" for p in targets)
        peers = f"        <initialPeersList>\n{peers}        </initialPeersList>\n"
    period_s, period_ns = divmod(HEARTBEAT_PERIOD_NS, 1_000_000_000)
    profiles = (
        "<profiles>\n"
        f"  <transport_descriptors>\n{''.join(transports)}  </transport_descriptors>\n"
        '  <participant profile_name="silc_participant" is_default_profile="true">\n'
        "    <rtps>\n"
        f"{prefix}"
        f"      <userTransports>\n{used}      </userTransports>\n"
        "      <useBuiltinTransports>false</useBuiltinTransports>\n"
        "      <builtin>\n"
        f"{discovery}"
        f"        <metatrafficUnicastLocatorList>{own}</metatrafficUnicastLocatorList>\n"
        f"{peers}"
        "      </builtin>\n"
        "    </rtps>\n"
        "  </participant>\n"
        '  <data_writer profile_name="silc_writer" is_default_profile="true">\n'
        "    <times>\n"
        f"      <heartbeatPeriod><sec>{period_s}</sec><nanosec>{period_ns}</nanosec></heartbeatPeriod>\n"
        "    </times>\n"
        "  </data_writer>\n"
        "</profiles>\n")
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n'
        "<!--\n"
        f"  Fast DDS profile of silc_ros / msg_tools ({setup.mode}): {what};\n"
        f"  {shm}, no builtin transports, no multicast socket; Fast DDS's own log lines on stderr.\n"
        "  Made by msg_tools/dds.py (profile_xml); see README \"Deployment\" for how it is selected.\n"
        "-->\n"
        '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
        f"{LOG_XML}"
        + "".join(f"  {line}\n" for line in profiles.splitlines())
        + "</dds>\n")


def loopback_profile_path() -> str:
    """Absolute path of the shipped loopback Fast DDS profile (``profile_xml(DdsSetup())``)."""
    return str(resources.files("msg_tools").joinpath("data/fastdds_loopback.xml"))


def _generated_folder() -> Path:
    return Path(tempfile.gettempdir()) / "silc-dds"


def is_own_profile(path: str) -> bool:
    """True for a profile of this module (the shipped loopback one, a generated one): not the user's own,
    so the environment's switch selects again (a child started with the parent's profile follows the switch)."""
    return path == loopback_profile_path() or Path(path).parent == _generated_folder()


def generated_profile_path(setup: DdsSetup) -> str:
    """Write the profile of ``setup`` once to ``<tmp>/silc-dds/<digest>.xml`` (atomically); its path."""
    text = profile_xml(setup)
    folder = _generated_folder()
    path = folder / f"{setup.mode}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.xml"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".profile.", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    return str(path)


def apply_dds_profile(environ: MutableMapping[str, str] | None = None, *, check_address: bool = True) -> str | None:
    """Select the profile the environment asks for in ``environ`` (default ``os.environ``).

    Returns the profile path in force, or ``None`` when the user opted out. Must run before the
    first DDS participant is created (``rclpy.init``). ``ValueError`` when a variable of the
    multi-host switch is malformed (the message names it), or, with ``check_address``, when the
    address the profile binds is not one of this host's (``msg-tools dds-profile`` prints another
    host's profile without that check).
    """
    env = os.environ if environ is None else environ
    if _false(env.get(OPT_OUT_VARIABLE, "1")):
        return None
    user_profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE") or env.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    if user_profile and is_own_profile(user_profile):
        user_profile = None
    if user_profile:
        profile = user_profile
    else:
        setup = dds_setup(env)
        if check_address:
            check_local_address(setup.address, INTERFACE_VARIABLE if env.get(INTERFACE_VARIABLE, "").strip()
                                else "the cell address")
        profile = loopback_profile_path() if setup == DdsSetup() else generated_profile_path(setup)
    for name in PROFILE_VARIABLES:
        env[name] = profile
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # SYSTEM_DEFAULT leaves the transports to the profile. With LOCALHOST, rmw_fastrtps adds
    # its own on top of it (sockets on 0.0.0.0 and on the host's interface address).
    if user_profile:
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT")
    else:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    return profile


#: The name every entry point calls (kept: the profile is the loopback one unless the switch is set).
apply_loopback_profile = apply_dds_profile
