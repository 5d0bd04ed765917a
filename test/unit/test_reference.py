"""``docs/REFERENCE.md`` is the text made from the tables (topics, parameters, report keys),
and the tables it is made from are the ones the code runs on."""

from types import SimpleNamespace

from ppo_explorer import reference
from ppo_explorer.launch.report import OPTIONAL_REPORT_KEYS, REPORT_KEYS, make_report
from ppo_explorer.launch.runner import MissionRun
from ppo_explorer.param_files import node_files
from spectral_allocator.ros import topics


def test_the_reference_is_made_from_the_tables():
    assert reference.REFERENCE.read_text() == reference.reference_text(), (
        "docs/REFERENCE.md differs from the tables: run python -m ppo_explorer.reference")


def test_it_holds_every_topic_parameter_and_report_key():
    text = reference.reference_text()
    for topic in topics.TOPICS:
        shown = topic.absolute if topic.scope == "team" else f"/R/{topic.name}"
        assert f"| `{shown}` | " in text, shown
        assert topic.description in text.replace("\\|", "|")
    for stem, spec in node_files().items():
        assert f"### {stem}" in text
        for name, _, _ in spec["rows"]:
            assert f"| `{name}` | " in text, (stem, name)
    for key, meaning in REPORT_KEYS:
        assert f"| `{key}` | {meaning} |" in text


def test_the_report_keys_are_what_make_report_writes():
    status = {"coverage": 1.0, "victims": [], "robots": {"robot1": {"state": "done"}}, "epoch": 1}
    monitor = SimpleNamespace(status=status, truth={"victims": [], "robots": []},
                              signing=SimpleNamespace(refused={}))
    run = MissionRun(success=True, reason="", interrupted=None, wall_s=1.0, exit_codes={}, monitor=monitor)
    args = SimpleNamespace(victims=0, seed=0, map="")
    plan = SimpleNamespace(graph=SimpleNamespace(num_nodes=10))
    report = make_report(args, monitor, run.outcome(args, plan, "greedy"))
    declared = [key for key, _ in REPORT_KEYS]
    assert len(declared) == len(set(declared))
    assert list(report) == [key for key in declared if key not in OPTIONAL_REPORT_KEYS]


def test_check_fails_on_a_drifted_document_and_writing_repairs_it(tmp_path, capsys):
    out = tmp_path / "REFERENCE.md"
    assert reference.main(["--out", str(out), "--check"]) == 1     # missing
    out.write_text(reference.reference_text().replace("| `/diagnostics` |", "| `/diag` |"))
    assert reference.main(["--out", str(out), "--check"]) == 1
    assert "out of date" in capsys.readouterr().err
    assert reference.main(["--out", str(out)]) == 0
    assert reference.main(["--out", str(out), "--check"]) == 0
    assert out.read_text() == reference.reference_text()
