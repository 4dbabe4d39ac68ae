"""Keep DDS traffic on loopback unless the user opts out.

Every entry script (``msg-tools``, ``silc-cell``, the nodes) calls
:func:`apply_loopback_profile` before ``rclpy.init``. It points Fast DDS at the
shipped XML profile ``msg_tools/data/fastdds_loopback.xml`` (SHM + UDPv4 bound
to 127.0.0.1, no builtin transports, unicast discovery to 127.0.0.1), so no
process of the cell opens a socket on an external interface.

Opt-out for multi-host cells: set ``SILC_DDS_LOOPBACK=0`` (the environment is
then left exactly as it is), or point ``FASTDDS_DEFAULT_PROFILES_FILE`` at your
own profile, which is respected.
"""
from __future__ import annotations

import os
from importlib import resources
from typing import MutableMapping

OPT_OUT_VARIABLE = "SILC_DDS_LOOPBACK"
PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


def loopback_profile_path() -> str:
    """Absolute path of the shipped loopback Fast DDS profile."""
    return str(resources.files("msg_tools").joinpath("data/fastdds_loopback.xml"))


def apply_loopback_profile(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Select the loopback profile in ``environ`` (default ``os.environ``).

    Returns the profile path in force, or ``None`` when the user opted out.
    Must run before the first DDS participant is created (``rclpy.init``).
    """
    env = os.environ if environ is None else environ
    if env.get(OPT_OUT_VARIABLE, "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    user_profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE") or env.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    profile = user_profile or loopback_profile_path()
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
