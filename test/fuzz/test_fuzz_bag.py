"""Hostile MCAP files: byte flips, truncations and garbage in bags/*.mcap give a clear BagError or the readable part.

Besides the shipped (lz4, CRC-checked) bags, the corpus holds an uncompressed copy without CRCs,
so that damage inside a chunk reaches the record parser instead of stopping at the CRC check.
"""

from __future__ import annotations

import contextlib
import io
import struct
import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer

from _hostile import COUNTS, fuzz_settings, mutated_bytes
from virdas_ros.bag.reader import MCAP_MAGIC, BagReader
from virdas_ros.bag.recover import recover
from virdas_ros.cli.main import main
from virdas_ros.core.errors import BagError

BAGS = Path(__file__).resolve().parents[2] / "bags"


def uncompressed_without_crcs(path: Path) -> bytes:
    """The messages of ``path`` rewritten in small uncompressed chunks with every CRC 0 (\"not computed\")."""
    reader = BagReader(path)
    messages = list(reader.messages())
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=2048, compression=CompressionType.NONE, enable_crcs=False)
    writer.start(profile="ros2", library="fuzz")
    schema_ids, channel_ids = {}, {}
    for message in messages:
        if message.channel_id not in channel_ids:
            channel = reader.channels[message.channel_id]
            schema = reader.schemas[channel.schema_id]
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            channel_ids[message.channel_id] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_ids[schema.id], dict(channel.metadata))
        writer.add_message(channel_ids[message.channel_id], message.log_time_ns, message.data,
                           message.publish_time_ns, message.sequence)
    writer.finish()
    return stream.getvalue()


def record_offsets(data: bytes) -> tuple[int, ...]:
    """Offsets of the top-level records (and of the records inside uncompressed chunks)."""
    offsets, position = [], len(MCAP_MAGIC)
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        offsets.append(position)
        if opcode == 0x06:  # chunk: start/end times, sizes, crc, compression, records
            body = position + 9
            compression_length = struct.unpack_from("<I", data, body + 28)[0]
            records = body + 32 + compression_length + 8
            if data[body + 32:body + 32 + compression_length] == b"":
                inner = records
                while inner + 9 <= position + 9 + length:
                    offsets.append(inner)
                    inner += 9 + struct.unpack_from("<Q", data, inner + 1)[0]
        position += 9 + length
    return tuple(offsets)


CORPUS = {path.name: path.read_bytes() for path in sorted(BAGS.glob("*.mcap"))}
CORPUS["peg_in_hole.nocrc.mcap"] = uncompressed_without_crcs(BAGS / "peg_in_hole.mcap")
AIMS = {name: record_offsets(data) for name, data in CORPUS.items()}
COUNT = {name: len(list(BagReader(BAGS / name).messages())) if (BAGS / name).exists() else None
         for name in CORPUS}
COUNT["peg_in_hole.nocrc.mcap"] = COUNT["peg_in_hole.mcap"]

damaged_bags = st.sampled_from(sorted(CORPUS)).flatmap(
    lambda name: st.tuples(st.just(name), mutated_bytes(CORPUS[name], AIMS[name])))


def bag_info_cli(path: Path) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["bag", "info", str(path)])
    return code, out.getvalue(), err.getvalue()


def test_the_corpus_reads_whole() -> None:
    with tempfile.TemporaryDirectory() as folder:
        for name, data in CORPUS.items():
            path = Path(folder) / name
            path.write_bytes(data)
            scan = BagReader(path).scan()
            assert scan.complete and not scan.problems, (name, scan.problems)
            assert scan.message_count == COUNT[name] > 0


@fuzz_settings(150)
@given(damaged_bags)
def test_damaged_bags_give_a_bag_error_or_the_readable_part(named) -> None:
    name, data = named
    COUNTS["bag: damaged bags/*.mcap, BagReader + recover"] += 1
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "damaged.mcap"
        path.write_bytes(data)
        try:
            reader = BagReader(path)
            scan = reader.scan()
        except BagError as error:
            assert "\n" not in str(error)
            return
        if data != CORPUS[name]:
            assert scan.message_count <= COUNT[name] + 64  # garbage can add at most what it is long
        if data[:len(data)] == CORPUS[name][:len(data)] and len(data) < len(CORPUS[name]):
            assert not scan.complete and scan.problems  # a plain truncation is always noticed
        readable = list(BagReader(path).messages())
        result = recover(path, Path(folder) / "recovered.mcap")
        assert result.readable_bytes <= len(data)
        again = BagReader(Path(folder) / "recovered.mcap").scan()
        assert again.complete and not again.problems, again.problems
        assert again.message_count == len(readable)


@fuzz_settings(100)
@given(damaged_bags)
def test_bag_info_on_damaged_bags_exits_0_1_or_2_without_a_traceback(named) -> None:
    _, data = named
    COUNTS["bag: damaged bags/*.mcap, `virdas bag info`"] += 1
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "damaged.mcap"
        path.write_bytes(data)
        code, out, err = bag_info_cli(path)
    assert code in (0, 1, 2), (code, err)
    assert "Traceback" not in out + err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("virdas bag: error: "), err
    else:
        assert "Messages:" in out
        if code == 1:
            assert "INCOMPLETE" in out or "warning:" in out
