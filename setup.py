"""Installs the virdas_ros Python package and its console scripts."""

from setuptools import find_packages, setup

package_name = "virdas_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["virdas_ros", "virdas_ros.*"]),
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
        ],
    },
)
