"""The Fast DDS profile of the graph's processes: UDP on loopback for one host, timing for all.

Fast DDS reads its XML profile once per process, when the first participant is created, from
the file named by ``FASTRTPS_DEFAULT_PROFILES_FILE`` (or ``FASTDDS_DEFAULT_PROFILES_FILE``).
:func:`use_graph_dds_profile` chooses one of the graph's two profiles unless one of those is
already set, so it must run before ``rclpy.init``. Every node entry point, CLI command and the
test harness call it; a user's own profile always wins.

- One host (``ROS_AUTOMATIC_DISCOVERY_RANGE`` unset or ``LOCALHOST``, no ``ROS_STATIC_PEERS``):
  ``fastdds_loopback.xml``, UDP on 127.0.0.1 only, no shared memory, discovery private to the
  host. The range is set to ``SYSTEM_DEFAULT`` with it: for ``LOCALHOST`` rmw_fastrtps
  (``rmw_fastrtps_shared_cpp/src/participant.cpp``, ``create_participant``) turns the profile's
  transports off and adds its own shared-memory and UDP transports after loading the profile,
  whatever the profile says; for ``SYSTEM_DEFAULT`` (and ``SUBNET``) it keeps the profile's.
- Several hosts (``SUBNET``, ``ROS_STATIC_PEERS``, or ``OFF``): ``fastdds_graph.xml``, which
  changes only timing and leaves transports and discovery to ROS 2.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

LOOPBACK_DDS_PROFILE = Path(__file__).with_name("fastdds_loopback.xml")
NETWORK_DDS_PROFILE = Path(__file__).with_name("fastdds_graph.xml")
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
RANGE_VARIABLE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
ONE_HOST_RANGES = ("", "LOCALHOST")

# The transports a benchmark or test can ask for by name (see transport_environment).
TRANSPORTS = ("loopback", "shm")


def use_graph_dds_profile(environment: MutableMapping[str, str] | None = None) -> Path | None:
    """Point Fast DDS at the graph's profile for this environment unless a profile is already chosen.

    Returns the profile in use if it is one of the graph's, None if the user's own is. With
    ``RMW_IMPLEMENTATION`` set to another middleware the variables are set but unread.
    """
    environment = os.environ if environment is None else environment
    chosen = [environment.get(name) for name in PROFILE_VARIABLES if environment.get(name)]
    if chosen:
        if chosen[0] == str(LOOPBACK_DDS_PROFILE) and environment.get(RANGE_VARIABLE, "").upper() in ONE_HOST_RANGES:
            # Inherited with a range set again to LOCALHOST: rmw would add shared memory to it.
            environment[RANGE_VARIABLE] = "SYSTEM_DEFAULT"
            return LOOPBACK_DDS_PROFILE
        return None
    one_host = (environment.get(RANGE_VARIABLE, "").upper() in ONE_HOST_RANGES
                and not environment.get("ROS_STATIC_PEERS"))
    if one_host:
        environment["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LOOPBACK_DDS_PROFILE)
        # The profile confines discovery to 127.0.0.1; LOCALHOST would bring shared memory back.
        environment[RANGE_VARIABLE] = "SYSTEM_DEFAULT"
        return LOOPBACK_DDS_PROFILE
    environment["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(NETWORK_DDS_PROFILE)
    return NETWORK_DDS_PROFILE


def transport_environment(transport: str) -> dict[str, str]:
    """The variables that give a one-host process the named transport, for side-by-side benchmarks.

    ``loopback``: the graph's default (UDP on 127.0.0.1, no shared memory). ``shm``: the graph's
    timing with rmw_fastrtps's LOCALHOST transports (shared memory and UDP), the graph's
    transport before the loopback profile.
    """
    if transport == "loopback":
        return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(LOOPBACK_DDS_PROFILE), RANGE_VARIABLE: "SYSTEM_DEFAULT"}
    if transport == "shm":
        return {"FASTRTPS_DEFAULT_PROFILES_FILE": str(NETWORK_DDS_PROFILE), RANGE_VARIABLE: "LOCALHOST"}
    raise ValueError(f"unknown transport {transport!r}: expected one of {', '.join(TRANSPORTS)}")
