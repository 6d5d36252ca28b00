"""The two-host fixture of the distributed tests: namespaces A and B, and the processes started in them."""

from __future__ import annotations

import os

import pytest

from virdas_ros.ros.dds_profile import NETWORK_DDS_PROFILE, PROFILE_VARIABLES
from virdas_ros.testing.netns import UDP_ONLY_ENV, Processes, two_hosts
from virdas_ros.testing.ros_harness import free_domain_id


@pytest.fixture
def hosts():
    with free_domain_id() as domain_id, two_hosts() as pair:
        # The graph's profile for several hosts (this test process has the one-host profile).
        environment = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
        environment["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(NETWORK_DDS_PROFILE)
        environment.update(UDP_ONLY_ENV)
        environment.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
                           PYTHONUNBUFFERED="1")
        environment.pop("ROS_STATIC_PEERS", None)
        processes = Processes(environment)
        try:
            yield pair, processes
        finally:
            processes.stop_all()
