"""ament_python package auv_dynamics: Linearized and nonlinear AUV diving model and the plant node."""

from setuptools import find_packages, setup

PACKAGE_NAME = "auv_dynamics"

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
    description="Linearized and nonlinear AUV diving model and the plant node.",
    license="Apache-2.0",
    entry_points={
        # a Ctrl-C while the node module imports is a stop (auv_ros.entry), not a traceback
        "console_scripts": [
            "plant = auv_ros.entry:plant",
        ],
        # composable node (`auv launch --composed`, `auv compose`): executable name -> Node class
        "auv_bringup.components": [
            "plant = auv_dynamics.plant_node:PlantNode",
        ],
    },
)
