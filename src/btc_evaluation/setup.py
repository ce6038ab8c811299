from glob import glob

from setuptools import find_packages, setup

package_name = "btc_evaluation"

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
    description="BTC Monte Carlo evaluation: data set generation, frontend evaluation, safety sweep.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "generate_dataset = btc_evaluation.generate_dataset:main",
            "generate_decision_dataset = btc_evaluation.decision_dataset:main",
            "choose_decision_threshold = btc_evaluation.decision_threshold:main",
            "decision_report = btc_evaluation.decision_report:main",
            "leave_one_out = btc_evaluation.leave_one_out:main",
            "evaluate_frontend = btc_evaluation.evaluate_frontend:main",
            "safety_sweep = btc_evaluation.sweep.cli:main",
        ],
    },
)
