"""What ``virdas bag info`` prints: topics, types, counts, duration and rates, and any damage found."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

from virdas_ros.bag.reader import BagReader, ScanResult


def _time_text(time_ns: int | None) -> str:
    if time_ns is None:
        return "-"
    moment = dt.datetime.fromtimestamp(time_ns / 1e9, tz=dt.UTC)
    return f"{moment:%b %d %Y %H:%M:%S.%f} UTC ({time_ns / 1e9:.9f})"


def topic_rate_hz(count: int, first_ns: int | None, last_ns: int | None) -> float | None:
    """Mean rate [Hz] of ``count`` messages spread from first to last, or None for fewer than two."""
    if count < 2 or first_ns is None or last_ns is None or last_ns <= first_ns:
        return None
    return (count - 1) / ((last_ns - first_ns) * 1e-9)


def format_info(path: Path, scan: ScanResult) -> str:
    start_ns, end_ns = scan.start_ns, scan.end_ns
    duration_s = (end_ns - start_ns) * 1e-9 if start_ns is not None and end_ns is not None else 0.0
    lines = [
        f"Files:             {path}",
        f"Bag size:          {scan.file_bytes / 1024:.1f} KiB",
        f"Storage id:        mcap (profile {scan.profile or '?'}, written by {scan.library or '?'})",
        f"ROS distro:        {scan.metadata.get('rosbag2', {}).get('ros_distro', '-')}",
        f"Duration:          {duration_s:.6f} s",
        f"Start:             {_time_text(start_ns)}",
        f"End:               {_time_text(end_ns)}",
        f"Messages:          {scan.message_count}",
        f"Status:            {'complete' if scan.complete else 'INCOMPLETE (readable part shown)'}",
        "Topic information:",
    ]
    width = max((len(t) for t in scan.topics), default=0)
    for topic, record in scan.topics.items():
        rate = topic_rate_hz(record.message_count, record.first_ns, record.last_ns)
        rate_text = f"{rate:.2f} Hz" if rate is not None else "-"
        lines.append(f"  Topic: {topic:<{width}} | Type: {record.type_name or '?'} | Count: {record.message_count} "
                     f"| Rate: {rate_text} | Serialization Format: {record.serialization_format}")
    for problem in scan.problems:
        lines.append(f"warning: {problem}")
    if not scan.complete:
        lines.append(f"note: {scan.readable_bytes} of {scan.file_bytes} bytes are readable; "
                     "`virdas bag recover` rewrites the readable part as a complete file")
    return "\n".join(lines)


def bag_info(path: str | Path) -> tuple[str, ScanResult]:
    path = Path(path)
    scan = BagReader(path).scan()
    return format_info(path, scan), scan
