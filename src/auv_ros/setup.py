"""ament_python package auv_ros: ROS 2 plumbing of the AUV nodes and tools: topic contract, QoS, diagnostics, spin helper, CDR decoding, entry points."""

from setuptools import find_packages, setup

PACKAGE_NAME = "auv_ros"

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
    description="ROS 2 plumbing of the AUV nodes and tools: topic contract, QoS, diagnostics, spin helper, CDR decoding, entry points.",
    license="Apache-2.0",
)
