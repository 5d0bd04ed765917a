"""Build script of the ``spectral_allocator`` ament_python package.

One ament package (``package.xml``) ships two Python packages: ``spectral_allocator``
and ``ppo_explorer``. Both names are registered in the ament resource index so that
``ros2 run spectral_allocator coordinator`` and ``ros2 run ppo_explorer agent`` both
resolve: ``ros2 run PKG EXE`` looks for ``<prefix of PKG>/lib/PKG/EXE``.

Console scripts normally all land in ``install_scripts`` (``lib/spectral_allocator``,
see setup.cfg). The ``install_scripts`` and ``develop`` commands below put each script
into ``lib/<top-level package of its entry point>`` instead, but only when the target
is that ament layout; a pip/wheel install into a virtual environment keeps every
script in ``bin/``.

The requirements are declared here and nowhere else: ``install_requires`` as ranges (the
APIs the code uses, so that a robot computer's own builds of torch or numpy fit), the
extras for the benchmarks, tensorboard and the tests. ``requirements-lock.txt`` pins the
exact versions CI installs within those ranges (``make venv``), and ``PIP_ONLY`` names
the distributions that rosdep cannot install (package.xml cannot name them).
"""

import os
import xml.etree.ElementTree as ET
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.develop import develop as _develop
from setuptools.command.install_scripts import install_scripts as _install_scripts

HERE = Path(__file__).resolve().parent
AMENT_PACKAGE = "spectral_allocator"
PYTHON_PACKAGES = ("spectral_allocator", "ppo_explorer")

CONSOLE_SCRIPTS = [
    "coordinator = spectral_allocator.nodes.coordinator:main",
    "agent = ppo_explorer.nodes.agent:main",
    "world = ppo_explorer.nodes.world:main",
]

INSTALL_REQUIRES = [
    # ROS 2 Jazzy from PyPI wheels (a ROS install provides them instead: rosdep, package.xml).
    "ros-jazzy-rclpy[fastrtps]>=7.1,<8",
    "ros-jazzy-common-interfaces>=5.3,<6",
    "numpy>=1.24,<3",
    # linprog(method="highs"), csgraph, cKDTree, lobpcg with a preconditioner.
    "scipy>=1.10",
    # nx.approximation.christofides.
    "networkx>=2.6",
    # The agent loads a TorchScript (torch.jit.load) or torch.export file (torch.export.load
    # with extra_files, .module(): 2.1); a robot computer's own build (a Jetson's) will do.
    "torch>=2.1,<3",
    # smoothed_aggregation_solver(...).aspreconditioner(), aggregation.standard_aggregation.
    "pyamg>=5.0",
    "matplotlib>=3.5",
    "tqdm>=4.60",
    "pyyaml>=5.4",
    "pillow>=9.0",
    # allocation.json is written straight from numpy arrays (OPT_SERIALIZE_NUMPY).
    "orjson>=3.10",
    # Each JSON mission message is a msgspec Struct, decoded and validated in one pass.
    "msgspec>=0.18",
    # python -m ppo_explorer.mission --record writes a rosbag2 (MCAP) with it: pure Python,
    # no rosbag2 install needed (0.11: Writer(version=9, storage_plugin=MCAP), the Jazzy store).
    "rosbags>=0.11",
    # The offline planner's paths over regions of 500 to 3,000 nodes (Rust local search,
    # abi3 wheels): ppo_explorer/core/offline_planner.py.
    "fast-tsp>=0.2.2",
    # The mission keyring: Ed25519 signatures of every team message (OpenSSL underneath).
    "cryptography>=41",
]
BENCH_REQUIRES = ["scikit-learn", "pymetis"]
# python -m ppo_explorer.train --tensorboard DIR (torch.utils.tensorboard.SummaryWriter): an
# extra, not a requirement, since it brings grpcio, protobuf, werkzeug and absl-py along.
TENSORBOARD_REQUIRES = ["tensorboard>=2.16"]
TEST_REQUIRES = [
    "pytest",
    # A per-test ceiling (setup.cfg's timeout): a hung test fails by name, the run goes on.
    "pytest-timeout",
    # make test runs the suite on one worker per core (test/conftest.py groups the process tests).
    "pytest-xdist>=3.2",
    "hypothesis",
    "ruff",
    "colcon-core",
    "colcon-ros",
    "colcon-python-setup-py",
    "ros-jazzy-ament-package",
    # make mutation (.ci/mutation.py): the pure cores' mutation score; not part of make test.
    "mutmut==3.10.0",
    # The tests run the benchmarks' smoke mode.
    *BENCH_REQUIRES,
    # test_train_tensorboard reads the event files back with tensorboard's EventAccumulator.
    *TENSORBOARD_REQUIRES,
]

#: Distribution -> the module it provides, for every requirement above that rosdistro has
#: no rosdep key for (test/data/rosdep_keys.txt is the snapshot of the keys read): package.xml
#: names them in a comment, not as depends, and on a ROS machine pip installs them
#: (docs/DEPLOYMENT.md, "Installing on a Jazzy machine"). test/unit/test_package_manifest.py
#: accepts an import without a rosdep key only if it is here.
PIP_ONLY = {
    "pyamg": "pyamg",
    "msgspec": "msgspec",
    "fast-tsp": "fast_tsp",
    "pymetis": "pymetis",
}


def _script_package(name):
    """Top-level Python package of console script ``name`` (its ``lib/`` folder)."""
    for spec in CONSOLE_SCRIPTS:
        script, target = (part.strip() for part in spec.split("=", 1))
        if script == name:
            return target.split(":", 1)[0].split(".", 1)[0]
    return AMENT_PACKAGE


def _script_dir(default_dir, script_name):
    """Where ``script_name`` goes when setuptools would write it to ``default_dir``.

    Only ``<prefix>/lib/spectral_allocator`` (the ament layout from setup.cfg) is
    rewritten, to ``<prefix>/lib/<package of the script>``; any other folder, such as a
    virtual environment's ``bin/`` or a wheel's scripts folder, is kept.
    """
    head, tail = os.path.split(os.path.normpath(default_dir))
    if tail != AMENT_PACKAGE or os.path.basename(head) != "lib":
        return default_dir
    return os.path.join(head, _script_package(script_name))


class install_scripts(_install_scripts):
    """``install_scripts`` that puts each console script into its package's ``lib/``."""

    def write_script(self, script_name, contents, mode="t", *ignored):
        default_dir = self.install_dir
        self.install_dir = _script_dir(default_dir, script_name)
        try:
            super().write_script(script_name, contents, mode, *ignored)
        finally:
            self.install_dir = default_dir


class develop(_develop):
    """``develop`` (``colcon build --symlink-install``) with the same script layout."""

    def write_script(self, script_name, contents, mode="t", blockers=()):
        default_dir = self.script_dir
        self.script_dir = _script_dir(default_dir, script_name)
        try:
            super().write_script(script_name, contents, mode, blockers)
        finally:
            self.script_dir = default_dir


#: The nodes' params files, relative to this folder (setup.py runs from it).
CONFIG_FILES = sorted(str(path.relative_to(HERE)) for path in (HERE / "config").glob("*.yaml"))
#: The launch files: ros2 launch spectral_allocator fleet.launch.py.
LAUNCH_FILES = sorted(str(path.relative_to(HERE)) for path in (HERE / "launch").glob("*.launch.py"))


def _version():
    return ET.parse(HERE / "package.xml").getroot().findtext("version").strip()


setup(
    name=AMENT_PACKAGE,
    version=_version(),
    # Here, not in setup.cfg: from there setuptools makes it a SpecifierSet, which
    # colcon's setup.py introspection cannot read back.
    python_requires=">=3.11",
    packages=find_packages(include=[f"{pkg}{sub}" for pkg in PYTHON_PACKAGES for sub in ("", ".*")]),
    # Globs that match nothing (no policies trained yet) are fine.
    package_data={
        "spectral_allocator": ["maps/*.yaml", "maps/*.yml", "maps/*.pgm", "maps/*.png"],
        "ppo_explorer": ["policies/*.pt"],
    },
    data_files=[
        (
            "share/ament_index/resource_index/packages",
            [f"resource/{pkg}" for pkg in PYTHON_PACKAGES],
        ),
        # ppo_explorer gets the same manifest so that its share/ folder exists. The ament
        # package's own entry comes last: colcon-ros looks the manifest up in a dict keyed
        # by source file and otherwise warns that package.xml is not installed.
        # RViz configuration of a mission (rviz2 -d share/spectral_allocator/rviz/mission.rviz).
        ("share/spectral_allocator/rviz", ["rviz/mission.rviz"]),
        *((f"share/{pkg}", ["package.xml"]) for pkg in reversed(PYTHON_PACKAGES)),
        # The nodes' params files (made by python -m ppo_explorer.param_files):
        # ros2 run ... --ros-args --params-file <prefix>/share/spectral_allocator/config/NODE.yaml
        (f"share/{AMENT_PACKAGE}/config", CONFIG_FILES),
        # ros2 launch spectral_allocator fleet.launch.py robots:=robot1,robot2 (docs/DEPLOYMENT.md).
        (f"share/{AMENT_PACKAGE}/launch", LAUNCH_FILES),
    ],
    install_requires=INSTALL_REQUIRES,
    extras_require={"bench": BENCH_REQUIRES, "tensorboard": TENSORBOARD_REQUIRES,
                    "test": TEST_REQUIRES},
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
    cmdclass={"install_scripts": install_scripts, "develop": develop},
)
