"""The graph's Fast DDS profiles: which one is chosen, that a user's own wins, and that Fast DDS accepts both."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest

from virdas_ros.ros.dds_profile import (
    LOOPBACK_DDS_PROFILE, NETWORK_DDS_PROFILE, PROFILE_VARIABLES, transport_environment, use_graph_dds_profile,
)

NAMESPACE = {"dds": "http://www.eprosima.com"}


@pytest.mark.parametrize("discovery_range", [None, "LOCALHOST", "localhost"])
def test_one_host_gets_the_loopback_profile_and_a_range_that_keeps_its_transports(discovery_range) -> None:
    environment = {"PATH": "/usr/bin"}
    if discovery_range is not None:
        environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    assert use_graph_dds_profile(environment) == LOOPBACK_DDS_PROFILE
    assert environment["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(LOOPBACK_DDS_PROFILE)
    # LOCALHOST would make rmw_fastrtps replace the profile's transports with shared memory and UDP.
    assert environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


@pytest.mark.parametrize("variables", [{"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},
                                       {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"},
                                       {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.2"}])
def test_several_hosts_get_the_timing_profile_and_keep_their_range(variables) -> None:
    environment = dict(variables)
    assert use_graph_dds_profile(environment) == NETWORK_DDS_PROFILE
    assert environment == {**variables, "FASTRTPS_DEFAULT_PROFILES_FILE": str(NETWORK_DDS_PROFILE)}


def test_a_users_own_profile_wins() -> None:
    for variable in PROFILE_VARIABLES:
        environment = {variable: "/etc/my_fastdds.xml", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        assert use_graph_dds_profile(environment) is None
        assert environment == {variable: "/etc/my_fastdds.xml", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def test_transports_by_name_for_the_benchmarks() -> None:
    assert transport_environment("loopback") == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(LOOPBACK_DDS_PROFILE),
                                                 "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}
    assert transport_environment("shm") == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(NETWORK_DDS_PROFILE),
                                            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with pytest.raises(ValueError, match="unknown transport 'tcp'"):
        transport_environment("tcp")


def _timing(profile) -> dict[str, str]:
    root = ElementTree.parse(profile).getroot()
    timing = {}
    for path in (".//dds:leaseDuration", ".//dds:leaseAnnouncement", ".//dds:initialAnnouncements",
                 ".//dds:heartbeatPeriod"):
        [element] = root.findall(path, NAMESPACE)
        timing[path] = ElementTree.tostring(element, encoding="unicode").split(">", 1)[1].strip()
    return timing


def test_the_two_profiles_have_the_same_timing() -> None:
    assert _timing(LOOPBACK_DDS_PROFILE) == _timing(NETWORK_DDS_PROFILE)


def test_the_loopback_profile_has_udp_on_loopback_only_and_no_data_sharing() -> None:
    root = ElementTree.parse(LOOPBACK_DDS_PROFILE).getroot()
    [descriptor] = root.findall(".//dds:transport_descriptor", NAMESPACE)
    assert descriptor.findtext("dds:type", namespaces=NAMESPACE) == "UDPv4"
    assert [a.text for a in descriptor.findall("dds:interfaceWhiteList/dds:address", NAMESPACE)] == ["127.0.0.1"]
    assert root.findtext(".//dds:useBuiltinTransports", namespaces=NAMESPACE) == "false"
    assert [k.text for k in root.findall(".//dds:data_sharing/dds:kind", NAMESPACE)] == ["OFF", "OFF"]


@pytest.mark.parametrize("discovery_range", ["LOCALHOST", "SUBNET"])
def test_fast_dds_loads_the_profile_without_complaint(tmp_path, discovery_range) -> None:
    """A participant made with the profile: Fast DDS parses it (an XML error, an unknown element
    included, is only logged, and the defaults are used instead) and accepts its values (an
    inconsistent lease and announcement period would make the participant fail)."""
    environment = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    environment["ROS_DOMAIN_ID"] = "101"  # the participant only needs to be made; no peer is awaited
    script = ("from virdas_ros.ros.dds_profile import use_graph_dds_profile; assert use_graph_dds_profile()\n"
              "import rclpy; rclpy.init(); node = rclpy.create_node('profile_check'); node.destroy_node()\n"
              "rclpy.shutdown(); print('participant made')")
    result = subprocess.run([sys.executable, "-c", script], env=environment, capture_output=True, text=True,
                            timeout=60, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "participant made" in result.stdout
    logged = result.stdout + result.stderr  # Fast DDS logs to standard output
    assert "XMLPARSER" not in logged and "Error" not in logged, logged


def test_the_loopback_profile_inherited_with_localhost_gets_its_range_back() -> None:
    environment = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(LOOPBACK_DDS_PROFILE), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert use_graph_dds_profile(environment) == LOOPBACK_DDS_PROFILE
    assert environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
