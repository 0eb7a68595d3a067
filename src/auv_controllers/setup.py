"""ament_python package auv_controllers: LQ servo and sliding-mode depth autopilot and its node."""

from setuptools import find_packages, setup

PACKAGE_NAME = "auv_controllers"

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
    description="LQ servo, sliding-mode and model-predictive depth autopilot and its node.",
    license="Apache-2.0",
    entry_points={
        # a Ctrl-C while the node module imports is a stop (auv_ros.entry), not a traceback
        "console_scripts": [
            "depth_autopilot = auv_ros.entry:depth_autopilot",
        ],
        # composable node (`auv launch --composed`, `auv compose`): executable name -> Node class
        "auv_bringup.components": [
            "depth_autopilot = auv_controllers.autopilot_node:DepthAutopilotNode",
        ],
    },
)
