"""What a test run can leave behind, found and removed: Fast DDS shared-memory files and child processes.

A process killed with SIGKILL cannot remove the shared-memory segments Fast DDS made for it
(``/dev/shm/fastrtps_*``, their ``_el`` lock files, ``sem.fastrtps_*`` semaphores and data-sharing
pools ``fast_datasharing_*``); they stay until the machine restarts. The graph's one-host profile
uses no shared memory, but a test may still start a process with it (to show the difference), and
any ROS 2 process on the machine may too. So the suite (``test/conftest.py``) records the
segments present when it starts and, at its end, removes those made since that no live process
has mapped or open: each of them belonged to a process that died without cleaning up. Segments
of other users' running processes are mapped, and those present before the run are not the
suite's: both are left alone.

A test that fails half-way can also leave a child process running (a node it started), which
would go on publishing on a domain id that the next test may reserve. :func:`kill_children` ends
every descendant of this process, and the suite calls it after each test.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import psutil

SHM_DIRECTORY = Path("/dev/shm")
FASTDDS_SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing")
# A segment younger than this may be one that a live process has created and not yet mapped.
FRESH_SEGMENT_S = 10.0


def is_fastdds_shm_name(name: str) -> bool:
    return name.startswith(FASTDDS_SHM_PREFIXES)


def fastdds_shm_files(directory: Path = SHM_DIRECTORY) -> set[str]:
    """Names of the Fast DDS shared-memory files in ``directory``."""
    try:
        return {entry.name for entry in os.scandir(directory) if is_fastdds_shm_name(entry.name)}
    except FileNotFoundError:
        return set()


def fastdds_shm_mappings(pid: int) -> set[str]:
    """The Fast DDS shared-memory files process ``pid`` has mapped (from ``/proc/<pid>/maps``) or open."""
    paths: set[str] = set()
    try:
        for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
            fields = line.split(maxsplit=5)
            if len(fields) == 6 and fields[5].startswith("/dev/shm/"):
                paths.add(fields[5].split(" (deleted)")[0])
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue  # closed while listed
            if target.startswith("/dev/shm/"):
                paths.add(target.split(" (deleted)")[0])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return set()  # the process ended while it was read
    return {p for p in paths if is_fastdds_shm_name(Path(p).name)}


def shm_files_in_use() -> set[str]:
    """Names of the shared-memory files any live process on the machine has mapped or open."""
    in_use: set[str] = set()
    for pid in psutil.pids():
        in_use |= {Path(p).name for p in fastdds_shm_mappings(pid)}
    return in_use


def remove_dead_fastdds_shm(baseline: set[str], directory: Path = SHM_DIRECTORY,
                            fresh_s: float = FRESH_SEGMENT_S) -> list[str]:
    """Remove the Fast DDS files of ``directory`` not in ``baseline`` that no live process uses.

    A file younger than ``fresh_s`` is kept (its process may be about to map it). Returns the
    names removed.
    """
    candidates = fastdds_shm_files(directory) - baseline
    if not candidates:
        return []
    in_use = shm_files_in_use()
    now_s = time.time()
    removed = []
    for name in sorted(candidates - in_use):
        path = directory / name
        try:
            if now_s - path.stat().st_mtime < fresh_s:
                continue
            path.unlink()
        except FileNotFoundError:
            continue  # removed by its own process meanwhile
        removed.append(name)
    return removed


def kill_children(timeout_s: float = 5.0) -> list[str]:
    """End every descendant of this process: SIGTERM, then SIGKILL after ``timeout_s``.

    Returns a description (pid and command line) of each process found.
    """
    children = psutil.Process().children(recursive=True)
    found = []
    for child in children:
        try:
            found.append(f"{child.pid} {' '.join(child.cmdline())[:200]}")
            child.terminate()
        except psutil.NoSuchProcess:
            continue
    _, alive = psutil.wait_procs(children, timeout=timeout_s)
    for child in alive:
        try:
            child.kill()
        except psutil.NoSuchProcess:
            continue
    psutil.wait_procs(alive, timeout=timeout_s)
    return found
