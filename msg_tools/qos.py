"""QoS used by the recorder and its rosbag2 (metadata version 9) representation.

The recorder subscribes to a topic, as ``ros2 bag record`` does (rosbag2's
``adapt_request_to_offers``), with a QoS adapted to the publishers present when it
subscribes:

* **reliable** when every publisher is reliable (a reliable reader gets every sample a
  reliable writer sends), else best-effort, which matches them all;
* **transient-local** when every publisher is transient-local, so the samples such
  publishers keep for late joiners (a latched ``/tf_static``, a job's commands) are
  recorded by a recorder started after them; else volatile (a mixed set gets rosbag2's
  warning: the latched samples are not retrieved);
* keep-last **100** (or the deepest transient-local publisher's depth, if deeper), so a
  burst that arrives while the recorder is busy writing a chunk is buffered by the
  middleware instead of being overwritten.

With no publisher known yet (a topic seen only through a subscriber) it is reliable,
volatile, keep-last 100.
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
# RMW_DURATION_INFINITE as Jazzy rosbag2 writes it (version 9; Humble wrote 2147483647 s 4294967295 ns).
_INFINITE_TIME = {"sec": 9223372036, "nsec": 854775807}


def recording_qos(offered: list[dict[str, Any]] | None = None, notice: Any = None) -> QoSProfile:
    """QoS of the recorder's subscription to a topic whose publishers offer ``offered`` (module docstring).

    ``notice(text)`` gets rosbag2's warnings for publishers that disagree (some reliable, some
    transient-local).
    """
    offered = offered or []
    profile = adapted_qos(offered, depth=RECORD_DEPTH)
    if notice is not None:
        for key, strong, weak, lost in (("reliability", "reliable", "best_effort", "Some messages from reliable "
                                         "publishers could be dropped."),
                                        ("durability", "transient_local", "volatile", "Previously-published "
                                         "latched messages will not be retrieved.")):
            values = [str(p.get(key, "")).lower() for p in offered]
            if 0 < values.count(strong) < len(values):
                notice(f"Some, but not all, publishers are offering {key} {strong}. Falling back to {weak} "
                       f"as it will connect to all publishers. {lost}")
    if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        profile.depth = max([profile.depth, *(int(p.get("depth", 0) or 0) for p in offered)])
    return profile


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


# --- ros2cli's --qos-* options (ros2topic/api/__init__.py: add_qos_arguments,
# profile_configure_short_keys, qos_profile_from_short_keys; echo.py: choose_qos) ---

QOS_OVERRIDES = ("qos_reliability", "qos_durability", "qos_depth", "qos_history",
                 "qos_liveliness", "qos_liveliness_lease_duration_seconds")


def add_qos_arguments(parser: Any, action: str, default_profile: str) -> None:
    """The ``--qos-profile/-depth/-history/-reliability/-durability/-liveliness`` options."""
    from rclpy.qos import (
        QoSDurabilityPolicy,
        QoSHistoryPolicy,
        QoSLivelinessPolicy,
        QoSPresetProfiles,
        QoSReliabilityPolicy,
    )

    parser.add_argument("--qos-profile", choices=QoSPresetProfiles.short_keys(),
                        default=default_profile,
                        help=f"QoS preset profile to {action} with (default: {default_profile})")
    parser.add_argument("--qos-depth", metavar="N", type=int,
                        help=f"queue size to {action} with (overrides the profile's depth)")
    preset = QoSPresetProfiles.get_from_short_key(default_profile)
    parser.add_argument("--qos-history", choices=QoSHistoryPolicy.short_keys(),
                        help=f"history to {action} with (overrides the profile's; default: "
                             f"{preset.history.short_key})")
    adapted = " (default: compatible with the running endpoints)" if action == "subscribe" else ""
    parser.add_argument("--qos-reliability", choices=QoSReliabilityPolicy.short_keys(),
                        help=f"reliability to {action} with (overrides the profile's){adapted}")
    parser.add_argument("--qos-durability", choices=QoSDurabilityPolicy.short_keys(),
                        help=f"durability to {action} with (overrides the profile's){adapted}")
    parser.add_argument("--qos-liveliness", choices=QoSLivelinessPolicy.short_keys(),
                        help=f"liveliness to {action} with (overrides the profile's)")
    parser.add_argument("--qos-liveliness-lease-duration-seconds", type=float, metavar="S",
                        help=f"liveliness lease duration to {action} with (s)")


def qos_from_arguments(args: Any) -> QoSProfile:
    """The ``--qos-profile`` preset with every given ``--qos-*`` override applied.

    As ros2cli's ``profile_configure_short_keys``: a depth is applied only when
    positive; a transient-local profile of depth 0 gets depth 1.
    """
    import copy

    from rclpy.qos import (
        QoSDurabilityPolicy,
        QoSHistoryPolicy,
        QoSLivelinessPolicy,
        QoSPresetProfiles,
        QoSReliabilityPolicy,
    )

    profile = copy.copy(QoSPresetProfiles.get_from_short_key(args.qos_profile))
    if args.qos_history:
        profile.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_durability:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_reliability:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_liveliness:
        profile.liveliness = QoSLivelinessPolicy.get_from_short_key(args.qos_liveliness)
    lease = args.qos_liveliness_lease_duration_seconds
    if lease and lease >= 0:
        profile.liveliness_lease_duration = Duration(nanoseconds=int(lease * 1e9))
    if args.qos_depth and args.qos_depth >= 0:
        profile.depth = args.qos_depth
    elif profile.durability == DurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile


def _all_or_fallback(offered: list[Any], strong: Any, weak: Any, enum_name: str,
                     notice: Any) -> Any:
    """``strong`` when every publisher offers it, else ``weak`` (notice if only some do)."""
    matching = sum(policy == strong for policy in offered)
    if matching == len(offered):
        return strong
    if matching:
        notice(f"Some, but not all, publishers are offering {enum_name}.{strong.name}. "
               f"Falling back to {enum_name}.{weak.name} as it will connect to all publishers")
    return weak


def subscription_qos_for(args: Any, publishers_qos: list[QoSProfile],
                         notice: Any = print) -> QoSProfile:
    """``ros2 topic echo``'s QoS: the overrides if any are given, else the preset adapted.

    Adaptation (``choose_qos``): reliable only if every publisher is reliable,
    transient-local only if every publisher is; a mixed set prints the
    fallback notice (on stdout, as ros2cli does). No publishers: the preset.
    """
    profile = qos_from_arguments(args)
    if any(getattr(args, name) is not None for name in QOS_OVERRIDES) or not publishers_qos:
        return profile
    profile.reliability = _all_or_fallback(
        [p.reliability for p in publishers_qos], ReliabilityPolicy.RELIABLE,
        ReliabilityPolicy.BEST_EFFORT, "QoSReliabilityPolicy", notice)
    profile.durability = _all_or_fallback(
        [p.durability for p in publishers_qos], DurabilityPolicy.TRANSIENT_LOCAL,
        DurabilityPolicy.VOLATILE, "QoSDurabilityPolicy", notice)
    return profile
