"""ament_python package auv_sim: Closed-loop simulation and Monte-Carlo studies of the depth autopilot (core, no ROS)."""

from setuptools import find_packages, setup

PACKAGE_NAME = "auv_sim"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="AUV controls team",
    maintainer_email="controls@example.com",
    description="Closed-loop simulation and Monte-Carlo studies of the depth autopilot (core, no ROS).",
    license="Apache-2.0",
)
