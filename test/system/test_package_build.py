"""The ament package builds with colcon, and both nodes start the way ``ros2 run`` finds them.

``ros2 run PKG EXE`` (ros2cli is not installed here) runs
``ament_index_python.get_package_prefix(PKG)/lib/PKG/EXE`` in the environment that
``source install/setup.sh`` leaves. This test builds the repository with the
virtual environment's colcon into a temporary workspace, sources the generated setup
script, resolves ``spectral_allocator coordinator``, ``ppo_explorer agent`` and
``ppo_explorer world`` that way and starts each until it logs that it is up, then
stops it with Ctrl-C. The nodes' params files are installed into
``share/spectral_allocator/config/`` and an installed node reads its file: started with
it and one value out of its range, it exits with ``node: parameter: ...`` (no
traceback), which it can only do after the file parsed.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
from helpers import LaunchedMission

REPO = Path(__file__).resolve().parents[2]
# colcon is installed next to the interpreter running the tests (the project's venv).
COLCON = Path(sys.executable).parent / "colcon"
AMENT_PACKAGE = "spectral_allocator"
EXECUTABLES = [("spectral_allocator", "coordinator"), ("ppo_explorer", "agent"),
               ("ppo_explorer", "world")]

BUILD_TIMEOUT_S = 420
# Every venv interpreter start may re-exec once (the ROS wheels' LD_LIBRARY_PATH hook)
# and the nodes import rclpy and torch.
RUN_TIMEOUT_S = 120
# Ceilings, innermost first: each command's (RUN_TIMEOUT_S), the build's, then this
# module's pytest-timeout, above the worst a test can add up (the build and the sourcing
# in the first test, and three commands), so that a slow build fails with colcon's output
# and never as pytest-timeout's stack dump.
pytestmark = pytest.mark.timeout(BUILD_TIMEOUT_S + 5 * RUN_TIMEOUT_S)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A colcon build of the repository: the install base and its sourced environment."""
    base = tmp_path_factory.mktemp("colcon_ws")
    install = base / "install"
    # The environment is inherited as is: the interpreter colcon runs setup.py with,
    # and the scripts' shebang, is this same venv, so the ROS wheels' bootstrap guard
    # and LD_LIBRARY_PATH already set for this process are the right ones.
    cmd = [str(COLCON), "--log-base", str(base / "log"), "build", "--base-paths", str(REPO)]
    cmd += ["--build-base", str(base / "build"), "--install-base", str(install)]
    build = subprocess.run(cmd, cwd=base, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert build.returncode == 0, f"{' '.join(cmd)} failed:\n{build.stdout}\n{build.stderr}"

    # What `source install/setup.sh` sets (AMENT_PREFIX_PATH, PYTHONPATH, ...).
    sourced = subprocess.run(
        ["sh", "-c", '. "$1/local_setup.sh" && env -0', "sh", str(install)],
        cwd=base,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        check=True,
    )
    env = dict(entry.split("=", 1) for entry in sourced.stdout.split("\0") if "=" in entry)
    return install, env


def test_colcon_installs_one_prefix_for_both_package_names(workspace, monkeypatch):
    install, env = workspace
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    prefixes = get_packages_with_prefixes()
    assert prefixes.get("spectral_allocator") == str(install / AMENT_PACKAGE)
    assert prefixes.get("ppo_explorer") == str(install / AMENT_PACKAGE)
    for package, _ in EXECUTABLES:
        assert (install / AMENT_PACKAGE / "share" / package / "package.xml").is_file()
    # The RViz configuration, where rviz2 -d and a launch file look (share/PKG/rviz).
    shipped = install / AMENT_PACKAGE / "share" / AMENT_PACKAGE / "rviz" / "mission.rviz"
    assert shipped.read_bytes() == (REPO / "rviz" / "mission.rviz").read_bytes()
    # The fleet launch file, where ros2 launch spectral_allocator fleet.launch.py finds it.
    launch = install / AMENT_PACKAGE / "share" / AMENT_PACKAGE / "launch" / "fleet.launch.py"
    assert launch.read_bytes() == (REPO / "launch" / "fleet.launch.py").read_bytes()


def test_colcon_installs_the_package_data(workspace):
    install, env = workspace
    site_packages = [Path(p) for p in env["PYTHONPATH"].split(os.pathsep) if p.startswith(str(install))]
    assert len(site_packages) == 1, env["PYTHONPATH"]
    data = [
        path.relative_to(REPO)
        for pattern in (
            "spectral_allocator/maps/*.yaml",
            "spectral_allocator/maps/*.pgm",
            "ppo_explorer/policies/*.pt",
        )
        for path in REPO.glob(pattern)
    ]
    missing = [str(path) for path in data if not (site_packages[0] / path).is_file()]
    assert not missing, f"not installed into {site_packages[0]}: {missing}"


def test_sourced_workspace_imports_the_installed_copy(workspace):
    install, env = workspace
    code = "import ppo_explorer as p, spectral_allocator as s; print(s.__file__, p.__file__)"
    result = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=install.parent,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    assert result.returncode == 0, result.stderr
    for path in result.stdout.split():
        assert Path(path).is_relative_to(install), f"{path} is not from the colcon install"


#: What each node logs once it is up and working (its first wait or its world built).
STARTED = {"coordinator": "active (no other coordinator heard)",
           "agent": "waiting for the map and an allocation", "world": " nodes at cell_size "}


@pytest.mark.parametrize(("package", "executable"), EXECUTABLES)
def test_ros2_run_finds_and_starts_the_node(workspace, monkeypatch, domain_id, package, executable):
    """The executable ``ros2 run`` resolves starts the node: it logs that it is up, and
    Ctrl-C ends it with exit status 0."""
    install, env = workspace
    # get_package_prefix reads AMENT_PREFIX_PATH from os.environ when called.
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    path = Path(get_package_prefix(package)) / "lib" / package / executable
    assert path.is_file(), f"ros2 run {package} {executable}: no {path}"
    assert os.access(path, os.X_OK), f"{path} is not executable"

    node_env = dict(env, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    launched = LaunchedMission([str(path)], node_env, cwd=install.parent)
    try:
        launched.wait_for(lambda: STARTED[executable] in launched.output(), f"{executable} started",
                          timeout=RUN_TIMEOUT_S)
    finally:
        launched.stop()
    assert launched.process.returncode == 0, f"{path} exited {launched.process.returncode} on Ctrl-C:\n" \
                                             f"{launched.output()}"
    assert "Traceback" not in launched.output(), launched.output()


CONFIG_FILES = ("coordinator.yaml", "agent.yaml", "world.yaml")


def test_colcon_installs_the_params_files(workspace):
    install, _ = workspace
    config = install / AMENT_PACKAGE / "share" / AMENT_PACKAGE / "config"
    installed = sorted(path.name for path in config.glob("*.yaml"))
    assert installed == sorted(CONFIG_FILES), f"{config}: {installed}"
    for name in CONFIG_FILES:
        assert (config / name).read_text() == (REPO / "config" / name).read_text(), name


#: (package, executable, params file, an override outside its range)
OUT_OF_RANGE = [("spectral_allocator", "coordinator", "coordinator.yaml", "status_period:=-1.0"),
                ("ppo_explorer", "agent", "agent.yaml", "max_nodes:=0"),
                ("ppo_explorer", "world", "world.yaml", "time_scale:=0.0")]


@pytest.mark.parametrize(("package", "executable", "file", "override"), OUT_OF_RANGE)
def test_an_installed_node_reads_its_file_and_names_an_out_of_range_value(
        workspace, monkeypatch, package, executable, file, override):
    install, env = workspace
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    path = Path(get_package_prefix(package)) / "lib" / package / executable
    params = install / AMENT_PACKAGE / "share" / AMENT_PACKAGE / "config" / file
    result = subprocess.run(
        [str(path), "--ros-args", "--params-file", str(params), "-p", override],
        env=dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
        cwd=install.parent,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    name = override.split(":=")[0]
    assert result.returncode != 0, result.stdout
    assert f"{executable}: {name}: outside its range" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr, result.stderr


def test_an_installed_node_names_a_value_of_the_wrong_type(workspace, monkeypatch):
    install, env = workspace
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    path = Path(get_package_prefix("ppo_explorer")) / "lib" / "ppo_explorer" / "world"
    result = subprocess.run([str(path), "--ros-args", "-p", "victims:=2.5"],
                            env=dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
                            cwd=install.parent, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert result.returncode != 0, result.stdout
    assert "world: Trying to set parameter 'victims' to '2.5'" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
