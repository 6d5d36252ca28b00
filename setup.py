"""Installs the virdas_ros Python package and its console scripts."""

from setuptools import find_packages, setup

package_name = "virdas_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["virdas_ros", "virdas_ros.*"]),
    package_data={"virdas_ros": ["ros/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="VIRDAS-ROS developers",
    maintainer_email="virdas-ros@example.org",
    description="Physics-based virtual assembly on ROS 2 Jazzy: DOF analysis, variable-stiffness spring, PyBullet, MCAP.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "virdas = virdas_ros.cli.main:main",
            "virdas_tracker_driver = virdas_ros.nodes.tracker_driver:main",
            "virdas_glove_driver = virdas_ros.nodes.glove_driver:main",
            "virdas_bag_player = virdas_ros.nodes.bag_player:main",
            "virdas_session_recorder = virdas_ros.nodes.session_recorder:main",
            "virdas_constraint_manager = virdas_ros.nodes.constraint_manager:main",
            "virdas_stiffness_controller = virdas_ros.nodes.stiffness_controller:main",
            "virdas_physics = virdas_ros.nodes.physics:main",
            "virdas_web_view = virdas_ros.nodes.web_view:main",
        ],
    },
)
