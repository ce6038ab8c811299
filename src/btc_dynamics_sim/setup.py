from glob import glob

from setuptools import find_packages, setup

package_name = "btc_dynamics_sim"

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
    description="Bidirectional-thrust quadrotor plant, closed-loop runner and sim node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = btc_dynamics_sim.sim_node:main",
            "px4_standin = btc_dynamics_sim.px4_standin_node:main",
        ],
    },
)
