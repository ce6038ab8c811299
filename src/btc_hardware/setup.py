from glob import glob

from setuptools import find_packages, setup

package_name = "btc_hardware"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs each package's test/ with pytest
    zip_safe=True,
    maintainer="BTC developers",
    maintainer_email="btc@example.org",
    description="BTC hardware interfaces: mocap odometry node, MAVLink bridge.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "mocap_node = btc_hardware.mocap_node:main",
            "mavlink_bridge = btc_hardware.mavlink_bridge:main",
            "px4_bridge = btc_hardware.px4_bridge:main",
        ],
    },
)
