"""ament_python / pip package of the adhesion sensor (observer side) and simulator (plant side)."""

import os
import subprocess
import sys
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

PACKAGE = "adhesion_sensor"


def warm_up(lib_dir: str) -> None:
    """Compile the kernels of the copy of the package in ``lib_dir`` into numba's cache
    (``adhesion-warm-up``), so that its first node starts in seconds, not after a minute of
    compiling. A failure (no numba, no interfaces yet) is a warning: the first node compiles."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [lib_dir, env.get("PYTHONPATH")]))
    # run in lib_dir: ``-m`` puts the working folder first on the path
    code = subprocess.call([sys.executable, "-m", "adhesion_sensor.tools.warm_up"], env=env,
                           cwd=lib_dir)
    if code:
        print(f"warning: adhesion-warm-up failed ({code}): the first node compiles its "
              "kernels (about a minute); run adhesion-warm-up once to avoid it")


class InstallWarm(install):
    """``install`` (colcon build, ``setup.py install``), then the kernels compiled; not into a
    staging ``--root`` (a wheel being built, a distribution package): the files move after."""

    def run(self):
        super().run()
        if not self.root:
            warm_up(os.path.abspath(self.install_lib))


class DevelopWarm(develop):
    """``develop`` (colcon build --symlink-install), then the kernels compiled."""

    def run(self):
        super().run()
        if not self.uninstall:
            warm_up(os.path.dirname(os.path.abspath(__file__)))

setup(
    cmdclass={"install": InstallWarm, "develop": DevelopWarm},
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
            "adhesion-warm-up = adhesion_sensor.tools.warm_up:main",
        ],
    },
)
