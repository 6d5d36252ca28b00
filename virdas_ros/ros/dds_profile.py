"""The Fast DDS profile of the graph's processes: faster rediscovery and repair after a restart.

Fast DDS reads its XML profile once per process, when the first participant is created, from
the file named by ``FASTRTPS_DEFAULT_PROFILES_FILE`` (or ``FASTDDS_DEFAULT_PROFILES_FILE``).
:func:`use_graph_dds_profile` names the graph's profile (``fastdds_graph.xml``, next to this
module) unless one of those is already set, so it must run before ``rclpy.init``. Every node
entry point and CLI command calls it; a user's own profile always wins.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

GRAPH_DDS_PROFILE = Path(__file__).with_name("fastdds_graph.xml")
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_graph_dds_profile(environment: MutableMapping[str, str] | None = None) -> Path | None:
    """Point Fast DDS at the graph's profile unless a profile is already chosen.

    Returns the profile in use if it is the graph's, None if the user's own is. With
    ``RMW_IMPLEMENTATION`` set to another middleware the variable is set but unread.
    """
    environment = os.environ if environment is None else environment
    if any(environment.get(name) for name in PROFILE_VARIABLES):
        return None
    environment["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(GRAPH_DDS_PROFILE)
    return GRAPH_DDS_PROFILE
