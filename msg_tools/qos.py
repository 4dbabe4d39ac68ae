"""QoS used by the recorder and its rosbag2 (metadata version 9) representation.

The recorder subscribes **reliable, volatile, keep-last depth 100**:

* reliable, because the cell's publishers are reliable and a reliable reader
  gets every sample a reliable writer sends (a best-effort reader would also
  match, but may silently drop samples under load);
* volatile, because a recorder only wants what is published while it runs and
  a volatile reader matches both volatile and transient-local writers;
* keep-last 100, so a burst of messages that arrives while the recorder is busy
  writing a chunk is buffered by the middleware instead of being overwritten.
"""
from __future__ import annotations

from typing import Any

from rclpy.duration import Duration, Infinite
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

RECORD_DEPTH = 100
# rmw's "infinite" duration as rosbag2 writes it into metadata.yaml.
_INFINITE_TIME = {"sec": 2147483647, "nsec": 4294967295}


def recording_qos() -> QoSProfile:
    """QoS profile of the recorder's subscriptions (see module docstring)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def adapted_qos(offered: list[dict[str, Any]] | None = None, depth: int = RECORD_DEPTH) -> QoSProfile:
    """Keep-last ``depth`` QoS compatible with every offered profile (as ros2cli adapts it).

    Reliable unless some publisher is best-effort; transient-local only when every
    publisher is transient-local. Used by ``echo``/``hz`` (offers of live publishers)
    and by ``play`` (offers recorded in the bag).
    """
    offered = offered or []
    reliability = ReliabilityPolicy.RELIABLE
    if any(str(p.get("reliability", "")).lower() == "best_effort" for p in offered):
        reliability = ReliabilityPolicy.BEST_EFFORT
    durability = DurabilityPolicy.VOLATILE
    if offered and all(str(p.get("durability", "")).lower() == "transient_local" for p in offered):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


def _duration(value: Duration) -> dict[str, int]:
    if value == Infinite or value.nanoseconds >= Infinite.nanoseconds:
        return dict(_INFINITE_TIME)
    sec, nsec = divmod(int(value.nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _policy_name(policy: Any) -> str:
    try:
        return policy.name.lower()
    except AttributeError:
        return "unknown"


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """One ``offered_qos_profiles`` entry in rosbag2 metadata version 9 form."""
    return {
        "history": _policy_name(qos.history),
        "depth": int(qos.depth),
        "reliability": _policy_name(qos.reliability),
        "durability": _policy_name(qos.durability),
        "deadline": _duration(qos.deadline),
        "lifespan": _duration(qos.lifespan),
        "liveliness": _policy_name(qos.liveliness if isinstance(qos.liveliness, LivelinessPolicy)
                                   else LivelinessPolicy(qos.liveliness)),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }
