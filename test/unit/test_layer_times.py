"""``.ci/layer_times.py``: tests and summed time per layer from a JUnit XML report."""

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / ".ci" / "layer_times.py"
spec = importlib.util.spec_from_file_location("layer_times", SCRIPT)
layer_times = importlib.util.module_from_spec(spec)
spec.loader.exec_module(layer_times)

REPORT = """<?xml version="1.0" encoding="utf-8"?>
<testsuites><testsuite name="pytest" tests="4">
<testcase classname="test.unit.test_a" name="test_one" time="1.5"/>
<testcase classname="test.unit.test_a" name="test_two" time="0.5"><failure message="x"/></testcase>
<testcase classname="test.node.test_b" name="test_three" time="30.0"/>
<testcase classname="test.system.test_c" name="test_four" time="90.0"><error message="y"/></testcase>
</testsuite></testsuites>
"""


def test_each_layer_gets_its_tests_time_and_failures(tmp_path, capsys):
    report = tmp_path / "results.xml"
    report.write_text(REPORT)
    assert layer_times.layer_times(report) == {"node": (1, 30.0, 0), "system": (1, 90.0, 1),
                                               "unit": (2, 2.0, 1)}
    assert layer_times.main([str(report)]) == 0
    out = capsys.readouterr().out
    assert "| unit | 2 | 1 | 0.0 min |" in out and "| system | 1 | 1 | 1.5 min |" in out


def test_a_missing_report_is_named(tmp_path, capsys):
    assert layer_times.main([str(tmp_path / "none.xml")]) == 1
    assert "none.xml: no such file (did pytest run?)" in capsys.readouterr().err
