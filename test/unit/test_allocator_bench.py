"""The allocator benchmark's smoke mode runs end to end and reports real figures."""

from helpers import run_tool


def main(argv):
    return run_tool("spectral_allocator.benchmarks.allocators", *argv)


def test_quick_benchmark_writes_a_table_with_every_method(tmp_path):
    assert main(["--quick", "--k", "3", "--methods", "ours", "ours-multilevel", "metis",
                 "metis-recursive", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "allocator_bench.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith(("| grid", "| office", "| floor"))]
    assert len(rows) == 12
    for row in rows:
        cells = [cell.strip() for cell in row.strip("|").split("|")]
        seconds, imbalance, pieces = float(cells[3]), float(cells[4]), int(cells[5])
        assert seconds > 0 and imbalance >= 1.0 and pieces >= 1
    ours = [row for row in rows if "| ours |" in row]
    assert all(float(row.split("|")[5]) <= 1.03 for row in ours)  # our balance guarantee

    metis = [[cell.strip() for cell in row.strip("|").split("|")] for row in rows
             if "| metis |" in row]
    assert metis and all(int(cells[5]) == 1 for cells in metis)   # k-way contiguous: one piece
