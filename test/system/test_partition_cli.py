"""The partition command, run as a user runs it (main() in process: test/unit/test_partition_command.py)."""

import subprocess
import sys


def test_module_runs_as_a_command(tmp_path):
    result = subprocess.run([sys.executable, "-m", "spectral_allocator.partition", "--robots", "2",
                             "--cell-size", "0.8", "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "allocation.png").exists()


