"""The graph's Fast DDS profile: chosen unless the user chose one, and accepted by Fast DDS."""

import os
import subprocess
import sys

from virdas_ros.ros.dds_profile import GRAPH_DDS_PROFILE, PROFILE_VARIABLES, use_graph_dds_profile


def test_the_graph_profile_is_used_when_no_profile_is_set() -> None:
    environment = {"PATH": "/usr/bin"}
    assert use_graph_dds_profile(environment) == GRAPH_DDS_PROFILE
    assert environment["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(GRAPH_DDS_PROFILE)


def test_a_users_own_profile_wins() -> None:
    for variable in PROFILE_VARIABLES:
        environment = {variable: "/etc/my_fastdds.xml"}
        assert use_graph_dds_profile(environment) is None
        assert environment == {variable: "/etc/my_fastdds.xml"}


def test_fast_dds_loads_the_profile_without_complaint(tmp_path) -> None:
    """A participant made with the profile: Fast DDS parses it (an XML error, an unknown element
    included, is only logged, and the defaults are used instead) and accepts its values (an
    inconsistent lease and announcement period would make the participant fail)."""
    environment = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"  # nothing to discover: no domain is shared
    script = ("from virdas_ros.ros.dds_profile import use_graph_dds_profile; assert use_graph_dds_profile()\n"
              "import rclpy; rclpy.init(); node = rclpy.create_node('profile_check'); node.destroy_node()\n"
              "rclpy.shutdown(); print('participant made')")
    result = subprocess.run([sys.executable, "-c", script], env=environment, capture_output=True, text=True,
                            timeout=60, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "participant made" in result.stdout
    logged = result.stdout + result.stderr  # Fast DDS logs to standard output
    assert "XMLPARSER" not in logged and "Error" not in logged, logged
