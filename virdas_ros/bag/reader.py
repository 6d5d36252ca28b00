"""Read MCAP recordings record by record, CRCs checked, keeping whatever is readable from a truncated or damaged file."""

from __future__ import annotations

import heapq
import mmap
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema

from virdas_ros.bag.metadata import ROSBAG2_METADATA_NAME, TopicRecord
from virdas_ros.core.errors import BagError

MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_PREFIX = struct.Struct("<BQ")


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression == "zstd":
        try:
            from compression import zstd  # Python 3.14
        except ImportError:
            try:
                from backports import zstd
            except ImportError:
                import zstandard as zstd
        return zstd.decompress(chunk.data)
    raise BagError(f"unsupported chunk compression {chunk.compression!r}")


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: its topic, type, receive and send time [ns since the epoch] and CDR bytes."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    channel_id: int
    sequence: int = 0


@dataclass
class ScanResult:
    """What a full pass over a file found."""

    topics: dict[str, TopicRecord] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    complete: bool = False
    readable_bytes: int = 0
    file_bytes: int = 0
    profile: str = ""
    library: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    @property
    def start_ns(self) -> int | None:
        starts = [t.first_ns for t in self.topics.values() if t.first_ns is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        ends = [t.last_ns for t in self.topics.values() if t.last_ns is not None]
        return max(ends) if ends else None


def resolve_bag_path(path: str | Path) -> Path:
    """The MCAP file of ``path``: the file itself, or the one file of a rosbag2 bag directory."""
    path = Path(path)
    if not path.is_dir():
        return path
    names: list[str] = []
    metadata_path = path / "metadata.yaml"
    if metadata_path.is_file():
        import yaml

        try:
            info = yaml.safe_load(metadata_path.read_text(encoding="utf-8")) or {}
            names = list(info.get("rosbag2_bagfile_information", {}).get("relative_file_paths", []))
        except (OSError, yaml.YAMLError, AttributeError) as error:
            raise BagError(f"cannot read {metadata_path}: {error}") from None
    if not names:
        names = sorted(p.name for p in path.glob("*.mcap"))
    if len(names) != 1:
        raise BagError(f"bag directory {path} holds {len(names)} storage files ({', '.join(names) or 'none'}); "
                       "expected exactly one .mcap file")
    if not names[0].endswith(".mcap"):
        raise BagError(f"bag directory {path} stores {names[0]!r}; only the mcap storage is supported")
    return path / names[0]


class BagReader:
    """A sequential, validating reader of one MCAP file.

    Every record is framed and length-checked before it is parsed, every chunk's CRC is
    checked, and a file that ends early (a recorder killed with SIGKILL) or has a
    damaged chunk still yields everything readable: the problems are collected in
    :attr:`problems` (and ``complete`` stays False) rather than raised. Only a file that
    is not MCAP at all raises BagError.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = resolve_bag_path(path)
        if not self.path.is_file():
            raise BagError(f"bag {str(self.path)!r} does not exist or is not a file")
        try:
            with self.path.open("rb") as stream:
                magic = stream.read(len(MCAP_MAGIC))
        except OSError as error:
            raise BagError(f"cannot read {self.path}: {error}") from None
        if magic != MCAP_MAGIC:
            raise BagError(f"{self.path} is not an MCAP file (its first bytes are {magic[:8]!r}, "
                           f"expected the MCAP magic {MCAP_MAGIC!r})")
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.problems: list[str] = []
        self.complete = False
        self.header: Header | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.readable_bytes = 0

    # ------------------------------------------------------------------ records

    def _problem(self, text: str) -> None:
        if text not in self.problems:
            self.problems.append(text)

    def _records(self) -> Iterator[tuple[int, object]]:
        """(file offset, record) for every readable top-level record; chunk records come whole."""
        self.complete = False
        with self.path.open("rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            yield from self._records_in(data, size)
        finally:
            data.close()

    def _records_in(self, data, size: int) -> Iterator[tuple[int, object]]:
        offset = len(MCAP_MAGIC)
        while True:
            if offset == size:
                self._problem(f"{self.path.name}: file ends at byte {size} without a footer "
                              "(recording was not finalized: killed, or still being written)")
                break
            if offset + _RECORD_PREFIX.size > size:
                self._problem(f"{self.path.name}: truncated at byte {size}: a record header is cut off")
                break
            opcode, length = _RECORD_PREFIX.unpack_from(data, offset)
            body_start = offset + _RECORD_PREFIX.size
            if body_start + length > size:
                self._problem(f"{self.path.name}: truncated at byte {size}: the record at byte {offset} "
                              f"(opcode {opcode:#04x}) needs {length} bytes, {size - body_start} remain")
                break
            body = data[body_start:body_start + length]
            try:
                record = self._parse(opcode, body, length)
            except Exception as error:  # noqa: BLE001 - any parse failure is damage
                self._problem(f"{self.path.name}: damaged record at byte {offset} (opcode {opcode:#04x}): {error}")
                break
            self.readable_bytes = body_start + length
            offset = body_start + length
            if record is not None:
                yield offset, record
            if isinstance(record, Footer):
                if data[offset:offset + len(MCAP_MAGIC)] == MCAP_MAGIC:
                    self.complete = True
                else:
                    self._problem(f"{self.path.name}: footer is not followed by the closing magic")
                break

    @staticmethod
    def _parse(opcode: int, body: bytes, length: int):
        stream = ReadDataStream(BytesIO(body))
        if opcode == Opcode.HEADER:
            return Header.read(stream)
        if opcode == Opcode.SCHEMA:
            return Schema.read(stream)
        if opcode == Opcode.CHANNEL:
            return Channel.read(stream)
        if opcode == Opcode.MESSAGE:
            return Message.read(stream, length)
        if opcode == Opcode.CHUNK:
            return Chunk.read(stream)
        if opcode == Opcode.METADATA:
            return Metadata.read(stream)
        if opcode == Opcode.FOOTER:
            return Footer.read(stream)
        return None  # indexes, statistics, attachments: not needed to read messages

    def _chunk_records(self, chunk: Chunk, offset: int) -> list[object] | None:
        try:
            data = _decompress(chunk)
        except BagError:
            raise
        except Exception as error:  # noqa: BLE001
            self._problem(f"{self.path.name}: chunk before byte {offset} cannot be decompressed "
                          f"({chunk.compression}): {error}; its messages are skipped")
            return None
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            self._problem(f"{self.path.name}: chunk before byte {offset} fails its CRC check "
                          f"(corrupt data); its messages are skipped")
            return None
        records: list[object] = []
        position = 0
        try:
            while position < len(data):
                opcode, length = _RECORD_PREFIX.unpack_from(data, position)
                body = data[position + _RECORD_PREFIX.size:position + _RECORD_PREFIX.size + length]
                if len(body) != length:
                    raise ValueError("record runs past the end of the chunk")
                record = self._parse(opcode, body, length)
                if record is not None:
                    records.append(record)
                position += _RECORD_PREFIX.size + length
        except Exception as error:  # noqa: BLE001
            self._problem(f"{self.path.name}: chunk before byte {offset} is damaged inside: {error}; "
                          "the rest of it is skipped")
        return records

    def _flat_records(self) -> Iterator[tuple[int, object, bool]]:
        """(offset, record, from_chunk) with chunks opened; messages of a chunk in log-time order."""
        for offset, record in self._records():
            if isinstance(record, Chunk):
                inner = self._chunk_records(record, offset)
                if inner is None:
                    continue
                messages = sorted((r for r in inner if isinstance(r, Message)), key=lambda m: m.log_time)
                for other in inner:
                    if not isinstance(other, Message):
                        yield offset, other, True
                for message in messages:
                    yield offset, message, True
            else:
                yield offset, record, False

    def _remember(self, record) -> None:
        if isinstance(record, Header):
            self.header = record
            if record.profile != "ros2":
                self._problem(f"{self.path.name}: profile is {record.profile!r}, not 'ros2'")
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)

    def type_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    # ------------------------------------------------------------------ public

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in file order (log-time order within each chunk), filtered by topic and time.

        Problems met on the way are added to :attr:`problems`; iteration then ends or skips
        the damaged chunk.
        """
        wanted = set(topics) if topics is not None else None
        for _, record, _ in self._flat_records():
            if not isinstance(record, Message):
                self._remember(record)
                continue
            channel = self.channels.get(record.channel_id)
            if channel is None:
                self._problem(f"{self.path.name}: message on unknown channel {record.channel_id} skipped")
                continue
            if wanted is not None and channel.topic not in wanted:
                continue
            if start_ns is not None and record.log_time < start_ns:
                continue
            if end_ns is not None and record.log_time > end_ns:
                continue
            yield BagMessage(channel.topic, self.type_name(channel), record.log_time, record.publish_time,
                             record.data, record.channel_id, record.sequence)

    def ordered_messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                         window: int = 4096) -> Iterator[BagMessage]:
        """Like :meth:`messages` but re-sorted across chunk boundaries within a window of messages."""
        heap: list[tuple[int, int, BagMessage]] = []
        for index, message in enumerate(self.messages(topics, start_ns)):
            heapq.heappush(heap, (message.log_time_ns, index, message))
            if len(heap) > window:
                yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]

    def scan(self) -> ScanResult:
        """Read the whole file once: topics with counts and time spans, and every problem."""
        topics_by_channel: dict[int, TopicRecord] = {}
        for message in self.messages():
            record = topics_by_channel.get(message.channel_id)
            if record is None:
                record = topics_by_channel[message.channel_id] = self._topic_record(message.channel_id)
            record.count(message.log_time_ns)
        for channel_id in self.channels:
            if channel_id not in topics_by_channel:
                topics_by_channel[channel_id] = self._topic_record(channel_id)
        merged: dict[str, TopicRecord] = {}
        for record in topics_by_channel.values():
            existing = merged.get(record.topic)
            if existing is None:
                merged[record.topic] = record
                continue
            existing.message_count += record.message_count
            existing.channel_ids += record.channel_ids
            for t in (record.first_ns, record.last_ns):
                if t is not None:
                    existing.first_ns = t if existing.first_ns is None else min(existing.first_ns, t)
                    existing.last_ns = t if existing.last_ns is None else max(existing.last_ns, t)
        return ScanResult(
            topics=dict(sorted(merged.items())), problems=list(self.problems), complete=self.complete,
            readable_bytes=self.readable_bytes, file_bytes=self.path.stat().st_size,
            profile=self.header.profile if self.header else "", library=self.header.library if self.header else "",
            metadata=dict(self.metadata),
        )

    def _topic_record(self, channel_id: int) -> TopicRecord:
        channel = self.channels[channel_id]
        schema = self.schemas.get(channel.schema_id)
        return TopicRecord(
            topic=channel.topic,
            type_name=schema.name if schema else "",
            serialization_format=channel.message_encoding,
            offered_qos_profiles=channel.metadata.get("offered_qos_profiles", ""),
            type_hash=channel.metadata.get("topic_type_hash", ""),
            schema_encoding=schema.encoding if schema else "",
            schema_text=schema.data.decode("utf-8", errors="replace") if schema else "",
            channel_ids=[channel_id],
        )

    @property
    def rosbag2_metadata(self) -> dict[str, str]:
        return self.metadata.get(ROSBAG2_METADATA_NAME, {})
