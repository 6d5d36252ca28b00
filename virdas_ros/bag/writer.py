"""Write rosbag2-compatible MCAP files: ros2 profile, ros2msg schemas, cdr messages, QoS metadata, periodic flush."""

from __future__ import annotations

import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from virdas_ros.bag.metadata import PROFILE, ROSBAG2_METADATA_NAME, SERIALIZATION_FORMAT, TopicRecord, rosbag2_metadata_record
from virdas_ros.bag.schemas import message_definition, type_hash
from virdas_ros.core.errors import BagError

COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4}
DEFAULT_CHUNK_SIZE_BYTES = 256 * 1024
DEFAULT_FLUSH_PERIOD_S = 0.5


def _library() -> str:
    try:
        return f"virdas_ros {version('virdas_ros')}; mcap {version('mcap')}"
    except PackageNotFoundError:
        return "virdas_ros"


class BagWriter:
    """One MCAP file, written as rosbag2's MCAP storage plugin writes it.

    Messages go into chunks of at most ``chunk_size_bytes``; a chunk is also closed and
    the file flushed to the operating system when ``flush_period_s`` has passed since the
    last flush (checked on every write and by :meth:`flush_if_due`). After a crash
    (SIGKILL) the file therefore holds every message up to the last flush: at most
    ``flush_period_s`` of data is lost, and the reader and ``virdas bag recover`` read the
    rest. :meth:`close` writes the ``rosbag2`` metadata record and the summary.
    """

    def __init__(self, path: str | Path, *, compression: str = "lz4",
                 chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
                 flush_period_s: float = DEFAULT_FLUSH_PERIOD_S, overwrite: bool = False) -> None:
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise BagError(f"compression {compression!r} unknown; expected one of {', '.join(COMPRESSIONS)}")
        if chunk_size_bytes < 1024:
            raise BagError(f"chunk size must be at least 1024 bytes, got {chunk_size_bytes}")
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path} exists already; not overwriting it")
        if self.path.parent and not self.path.parent.is_dir():
            raise BagError(f"directory {self.path.parent} does not exist")
        try:
            self._stream: BinaryIO = self.path.open("wb")
        except OSError as error:
            raise BagError(f"cannot create {self.path}: {error}") from None
        self._writer = Writer(self._stream, chunk_size=chunk_size_bytes, compression=COMPRESSIONS[compression],
                              enable_crcs=True)
        self._writer.start(profile=PROFILE, library=_library())
        self.flush_period_s = float(flush_period_s)
        self._last_flush = time.monotonic()
        self._schema_ids: dict[str, int] = {}
        self._sequences: dict[int, int] = {}
        self.topics: dict[int, TopicRecord] = {}
        self.closed = False

    def add_topic(self, topic: str, type_name: str, offered_qos_profiles: str = "", *,
                  schema_text: str | None = None, schema_encoding: str = "ros2msg",
                  topic_type_hash: str | None = None, serialization_format: str = SERIALIZATION_FORMAT) -> int:
        """Register a channel for ``topic`` of ``type_name``; returns its id.

        The schema is built from the installed .msg files unless ``schema_text`` is given
        (e.g. copied from another bag); a type without one gets an empty schema.
        """
        if type_name not in self._schema_ids:
            if schema_text is None:
                try:
                    schema_text = message_definition(type_name)
                except BagError:
                    schema_text, schema_encoding = "", ""
            self._schema_ids[type_name] = self._writer.register_schema(
                name=type_name, encoding=schema_encoding, data=schema_text.encode("utf-8"))
        topic_type_hash = type_hash(type_name) if topic_type_hash is None else topic_type_hash
        metadata = {"offered_qos_profiles": offered_qos_profiles}
        if topic_type_hash:
            metadata["topic_type_hash"] = topic_type_hash
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=serialization_format, schema_id=self._schema_ids[type_name],
            metadata=metadata)
        self.topics[channel_id] = TopicRecord(
            topic=topic, type_name=type_name, serialization_format=serialization_format,
            offered_qos_profiles=offered_qos_profiles, type_hash=topic_type_hash or "",
            schema_encoding=schema_encoding, schema_text=schema_text or "", channel_ids=[channel_id])
        self._sequences[channel_id] = 0
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None,
              sequence: int | None = None) -> None:
        """Append one serialized message; ``log_time_ns`` is the receive time [ns since the epoch].

        ``sequence``: the publisher's own message counter where known (the recorder gives the DDS
        publication sequence number, MCAP's "message counter assigned by publisher", kept to its
        low 32 bits); else the writer numbers the channel's messages 1, 2, ...
        """
        record = self.topics.get(channel_id)
        if record is None:
            raise BagError(f"channel {channel_id} was never added to {self.path}")
        self._sequences[channel_id] += 1
        sequence = self._sequences[channel_id] if not sequence else int(sequence) & 0xFFFFFFFF
        self._writer.add_message(channel_id=channel_id, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 sequence=sequence)
        record.count(int(log_time_ns))
        self.flush_if_due()

    def flush_if_due(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    @property
    def message_count(self) -> int:
        return sum(record.message_count for record in self.topics.values())

    def close(self) -> None:
        """Write the rosbag2 metadata record, the summary and the closing magic; idempotent."""
        if self.closed:
            return
        self.closed = True
        self._writer.flush()
        self._writer.add_metadata(ROSBAG2_METADATA_NAME,
                                  rosbag2_metadata_record(self.path.name, list(self.topics.values())))
        self._writer.finish()
        self._stream.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
