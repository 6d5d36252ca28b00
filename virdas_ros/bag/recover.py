"""Rewrite the readable part of a damaged or unfinalized MCAP recording as a complete rosbag2-compatible file."""

from __future__ import annotations

from pathlib import Path

from virdas_ros.bag.reader import BagReader, ScanResult
from virdas_ros.bag.writer import BagWriter
from virdas_ros.core.errors import BagError


def _copy_channel(reader: BagReader, writer: BagWriter, channel_id: int) -> int:
    channel = reader.channels[channel_id]
    schema = reader.schemas.get(channel.schema_id)
    return writer.add_topic(
        channel.topic, schema.name if schema else "", channel.metadata.get("offered_qos_profiles", ""),
        schema_text=schema.data.decode("utf-8", errors="replace") if schema else "",
        schema_encoding=schema.encoding if schema else "",
        topic_type_hash=channel.metadata.get("topic_type_hash", ""),
        serialization_format=channel.message_encoding)


def recover(input_path: str | Path, output_path: str | Path, *, overwrite: bool = False,
            compression: str = "lz4") -> ScanResult:
    """Copy every readable message (times, schemas, QoS metadata kept) and every readable channel
    into a new, finalized file. Returns the scan of the input, whose ``problems`` say what was lost."""
    input_path, output_path = Path(input_path), Path(output_path)
    if output_path.exists() and input_path.resolve() == output_path.resolve():
        raise BagError("recover needs a different output file than its input")
    reader = BagReader(input_path)
    channel_map: dict[int, int] = {}
    with BagWriter(output_path, overwrite=overwrite, compression=compression, flush_period_s=1e9) as writer:
        for message in reader.messages():
            out_id = channel_map.get(message.channel_id)
            if out_id is None:
                out_id = channel_map[message.channel_id] = _copy_channel(reader, writer, message.channel_id)
            writer.write(out_id, message.log_time_ns, message.data, message.publish_time_ns)
        for channel_id in sorted(set(reader.channels) - set(channel_map)):  # topics without messages
            _copy_channel(reader, writer, channel_id)
    return ScanResult(problems=list(reader.problems), complete=reader.complete,
                      readable_bytes=reader.readable_bytes, file_bytes=reader.path.stat().st_size)
