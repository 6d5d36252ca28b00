"""QoS profiles as rosbag2 (metadata version 9) writes them in ``offered_qos_profiles`` YAML."""

from __future__ import annotations

from typing import Any

import yaml

from virdas_ros.core.errors import BagError

INFINITE_DURATION_NS = 2**63 - 1
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}


def _duration(nanoseconds: int) -> dict[str, int]:
    nanoseconds = INFINITE_DURATION_NS if nanoseconds in (0, None) else int(nanoseconds)
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def qos_to_dict(profile: Any) -> dict[str, Any]:
    """One rclpy QoSProfile as the rosbag2 v9 mapping (durations {sec, nsec}, 0 written as infinite)."""
    return {
        "history": _HISTORY.get(int(profile.history), "unknown"),
        "depth": int(profile.depth),
        "reliability": _RELIABILITY.get(int(profile.reliability), "unknown"),
        "durability": _DURABILITY.get(int(profile.durability), "unknown"),
        "deadline": _duration(profile.deadline.nanoseconds),
        "lifespan": _duration(profile.lifespan.nanoseconds),
        "liveliness": _LIVELINESS.get(int(profile.liveliness), "unknown"),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def dump_offered_qos(profiles: list[Any]) -> str:
    """YAML text of a list of rclpy QoSProfiles (one per publisher), or '' for none."""
    dicts = [qos_to_dict(profile) for profile in profiles]
    return yaml.safe_dump(dicts, sort_keys=False, default_flow_style=False) if dicts else ""


def parse_offered_qos(text: str) -> list[dict[str, Any]]:
    """The profiles in an ``offered_qos_profiles`` string (v9 names or older integer enums)."""
    if not text or not text.strip():
        return []
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise BagError(f"offered_qos_profiles is not valid YAML: {error}") from None
    if data is None:
        return []
    if not isinstance(data, list) or not all(isinstance(item, dict) for item in data):
        raise BagError("offered_qos_profiles must be a YAML list of mappings")
    return data


def _enum(value: Any, names: dict[int, str], default: int) -> int:
    if isinstance(value, int):
        return value
    reverse = {name: number for number, name in names.items()}
    return reverse.get(str(value).lower(), default)


def playback_qos(text: str, default_depth: int = 1000):
    """The QoS a player offers for a recorded topic, as ``ros2 bag play`` does: reliable and
    transient-local only if every recorded publisher offered it, and a deep keep-last history."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profiles = parse_offered_qos(text)
    reliable = all(_enum(p.get("reliability"), _RELIABILITY, 1) == 1 for p in profiles)
    latched = bool(profiles) and all(_enum(p.get("durability"), _DURABILITY, 2) == 1 for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=default_depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def recording_qos(publisher_profiles: list[Any], depth: int = 10000):
    """The QoS a recorder subscribes with: compatible with every publisher, and never the reason a
    message is dropped (reliable when all publishers are, deep history)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(publisher_profiles) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in publisher_profiles)
    latched = bool(publisher_profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
