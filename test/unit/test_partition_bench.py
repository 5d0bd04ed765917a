"""The whole-command benchmark's smoke mode runs end to end and reports real figures."""

from helpers import run_tool


def main(argv):
    return run_tool("spectral_allocator.benchmarks.partition_command", *argv)


def test_quick_partition_benchmark_times_the_command_and_each_call(tmp_path):
    assert main(["--quick", "--k", "2", "--graphs", "fine", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "partition_bench.md").read_text()
    rows = [[cell.strip() for cell in line.strip("|").split("|")]
            for line in table.splitlines() if line.startswith("| fine")]
    assert [row[2] for row in rows] == ["whole command", "allocate() alone", "sklearn amg alone",
                                        "metis k-way contiguous alone", "metis recursive alone"]
    command = rows[0]
    assert float(command[3]) > 0 and float(command[6]) > 0 and 10 < float(command[7]) < 4096
    for row in rows[1:]:
        low, high = (float(part) for part in row[5].split(" - "))
        # The median of the rounds' ratios lies between the smallest and the largest.
        assert float(row[3]) > 0 and 0 < low <= float(row[4]) <= high and int(row[8]) > 0
