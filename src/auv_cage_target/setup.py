"""ament_python package auv_cage_target: Heaving recovery-cage motion (sea state, ship RAO, tether) and its node."""

from setuptools import find_packages, setup

PACKAGE_NAME = "auv_cage_target"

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
    description="Heaving recovery-cage motion (sea state, ship RAO, tether) and its node.",
    license="Apache-2.0",
    entry_points={
        # a Ctrl-C while the node module imports is a stop (auv_ros.entry), not a traceback
        "console_scripts": [
            "cage = auv_ros.entry:cage",
        ],
        # composable node (`auv launch --composed`, `auv compose`): executable name -> Node class
        "auv_bringup.components": [
            "cage = auv_cage_target.cage_node:CageTargetNode",
        ],
    },
)
