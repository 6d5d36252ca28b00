"""The rosbag2 bag-file information (metadata version 9) that the ``rosbag2`` MCAP metadata record holds."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import yaml

from virdas_ros.bag.qos import parse_offered_qos
from virdas_ros.core.errors import BagError

ROSBAG2_METADATA_NAME = "rosbag2"
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
PROFILE = "ros2"
SERIALIZATION_FORMAT = "cdr"


@dataclass
class TopicRecord:
    """What a bag knows about one topic (one channel), including its message count and time span."""

    topic: str
    type_name: str
    serialization_format: str = SERIALIZATION_FORMAT
    offered_qos_profiles: str = ""
    type_hash: str = ""
    schema_encoding: str = "ros2msg"
    schema_text: str = ""
    message_count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    channel_ids: list[int] = field(default_factory=list)

    def count(self, log_time_ns: int) -> None:
        self.message_count += 1
        if self.first_ns is None or log_time_ns < self.first_ns:
            self.first_ns = log_time_ns
        if self.last_ns is None or log_time_ns > self.last_ns:
            self.last_ns = log_time_ns


def bagfile_information(file_name: str, topics: list[TopicRecord]) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping for one MCAP file holding ``topics``."""
    starts = [t.first_ns for t in topics if t.first_ns is not None]
    ends = [t.last_ns for t in topics if t.last_ns is not None]
    start_ns = min(starts) if starts else 0
    duration_ns = (max(ends) - start_ns) if ends else 0
    message_count = sum(t.message_count for t in topics)
    topics_with_count = []
    for t in topics:
        topics_with_count.append({
            "topic_metadata": {
                "name": t.topic,
                "type": t.type_name,
                "serialization_format": t.serialization_format,
                "offered_qos_profiles": _qos_list(t.offered_qos_profiles),
                "type_description_hash": t.type_hash,
            },
            "message_count": t.message_count,
        })
    return {
        "version": ROSBAG2_METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration_ns},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": message_count,
        "topics_with_message_count": topics_with_count,
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{
            "path": file_name,
            "starting_time": {"nanoseconds_since_epoch": start_ns},
            "duration": {"nanoseconds": duration_ns},
            "message_count": message_count,
        }],
        "custom_data": {},
        "ros_distro": ROS_DISTRO,
    }


def _qos_list(text: str) -> list[dict[str, Any]]:
    try:
        return parse_offered_qos(text)
    except BagError:
        return []


def serialized_metadata(file_name: str, topics: list[TopicRecord]) -> str:
    """YAML text of :func:`bagfile_information`, as rosbag2 stores it under ``serialized_metadata``."""
    return yaml.safe_dump(bagfile_information(file_name, topics), sort_keys=False, default_flow_style=False)


def rosbag2_metadata_record(file_name: str, topics: list[TopicRecord]) -> dict[str, str]:
    return {"serialized_metadata": serialized_metadata(file_name, topics), "ros_distro": ROS_DISTRO}
