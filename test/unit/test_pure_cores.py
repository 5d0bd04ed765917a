"""The cores and their unit tests run where rclpy cannot be imported.

``test_architecture`` reads the imports; this runs them: a child interpreter in which any
import of ``rclpy`` fails imports every module of both cores, and runs the coordinator's
core and the tracker's pieces' tests (without ``conftest.py``, whose fixtures are rclpy's).
"""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PURE_TESTS = ("test/unit/test_coordinator_core.py", "test/unit/test_mission_pieces.py")

BLOCK_RCLPY = """
import sys

class BlockRclpy:
    def find_spec(self, name, path=None, target=None):
        if name == "rclpy" or name.startswith("rclpy."):
            raise ImportError(f"{name} is blocked: this must run without rclpy")
        return None

sys.meta_path.insert(0, BlockRclpy())
"""

IMPORT_CORES = BLOCK_RCLPY + """
import importlib, pkgutil
for package in ("spectral_allocator.core", "ppo_explorer.core"):
    for module in pkgutil.iter_modules(importlib.import_module(package).__path__):
        importlib.import_module(f"{package}.{module.name}")
        print(f"{package}.{module.name}")
"""

RUN_TESTS = BLOCK_RCLPY + """
import pytest
sys.exit(pytest.main(["-q", "-p", "no:cacheprovider", "--noconftest", "-o", "addopts=", *sys.argv[1:]]))
"""


def run(code: str, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=REPO, capture_output=True,
                          text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": f"{REPO}:{REPO / 'test'}"})


def test_every_core_module_imports_without_rclpy():
    result = run(IMPORT_CORES)
    assert result.returncode == 0, result.stderr[-3000:]
    imported = result.stdout.split()
    assert "spectral_allocator.core.coordinator_core" in imported
    assert "spectral_allocator.core.mission_tracker" in imported
    assert "ppo_explorer.core.engine" in imported


def test_the_coordinator_core_and_tracker_tests_pass_without_rclpy():
    result = run(RUN_TESTS, *PURE_TESTS)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert " passed" in result.stdout and "failed" not in result.stdout


def test_the_block_refuses_rclpy():
    # The check above must be able to fail: under the block, rclpy does not import.
    result = run(BLOCK_RCLPY + "import rclpy\n")
    assert result.returncode != 0 and "rclpy is blocked" in result.stderr
