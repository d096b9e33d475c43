"""ament_python / pip package of the adhesion sensor (observer side) and simulator (plant side)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "adhesion_sensor"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["adhesion_sensor", "adhesion_sensor.*", "adhesion_sim",
                                    "adhesion_sim.*"]),
    package_data={"adhesion_sim": ["scenarios/*.yaml"],
                  "adhesion_sensor.security": ["policy.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/security", ["adhesion_sensor/security/policy.xml"]),
    ],
    install_requires=["numpy", "numba", "rosbags", "PyYAML", "pyarrow"],
    extras_require={"plots": ["matplotlib"], "survey": ["dask[distributed]"],
                    "security": ["cryptography"]},
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="adhesion_sensor maintainers",
    maintainer_email="maintainers@adhesion-sensor.org",
    description="Cascaded sliding-mode observer of wheel-rail adhesion, with a plant simulator.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "adhesion_observer = adhesion_sensor.nodes.executables:observer",
            "adhesion_observer_managed = adhesion_sensor.nodes.executables:managed_observer",
            "plant_node = adhesion_sim.executables:plant",
            "traction_controller = adhesion_sim.executables:traction_controller",
            "adhesion-replay = adhesion_sensor.tools.replay:main",
            "adhesion-demo = adhesion_sensor.tools.demo:main",
            "adhesion-benchmark = adhesion_sensor.tools.benchmark:main",
            "adhesion-make-bags = adhesion_sim.make_bags:main",
            "adhesion-record = adhesion_sim.recorder:main",
            "adhesion-survey = adhesion_sensor.tools.survey:main",
            "adhesion-make-fleet = adhesion_sim.fleet:main",
            "adhesion-params = adhesion_sensor.tools.params_file:main",
            "adhesion-keystore = adhesion_sensor.tools.keystore:main",
            "adhesion-calibrate = adhesion_sensor.tools.calibrate:main",
        ],
    },
)
