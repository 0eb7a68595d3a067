"""ament_python package auv_bringup: Runner (auv run / auv launch), offline simulation, tools and reports."""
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
        # the workspace's config/ (vehicle, design, node parameters, graph) for colcon installs
        ("share/" + PACKAGE_NAME + "/config", sorted(glob("../../config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="AUV controls team",
    maintainer_email="controls@example.com",
    description="Runner (auv run / auv launch), offline simulation, tools and reports.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            'auv = auv_bringup.cli:main',
        ],
    },
)
