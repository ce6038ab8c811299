from glob import glob

from setuptools import find_packages, setup

package_name = "btc_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs each package's test/ with pytest
    zip_safe=True,
    maintainer="BTC developers",
    maintainer_email="btc@example.org",
    description="BTC graph bringup: launcher, recorder, replay, demo.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder = btc_bringup.recorder_node:main",
            "replay = btc_bringup.replay_node:main",
            "launch_graph = btc_bringup.launcher:main",
            "graph_container = btc_bringup.container:main",
            "demo = btc_bringup.demo:main",
        ],
    },
)
