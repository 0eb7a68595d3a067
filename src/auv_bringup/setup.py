"""ament_python package auv_bringup: The auv command: runner (auv run / auv launch), tools, reports and config/."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "auv_bringup"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        # config/ (vehicle, design, node parameters, graph): found through the ament index
        # (auv_ros.paths.default_config_dir); `make setup` links it there for the source tree
        ("share/" + PACKAGE_NAME + "/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="AUV controls team",
    maintainer_email="controls@example.com",
    description="The auv command: runner (auv run / auv launch), tools, reports and config/.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "auv = auv_bringup.cli:main",
        ],
    },
)
