"""The launcher's exit paths that need no mission: the stop escalation of
:func:`ppo_explorer.launch.children.stop_all`, a child's death with its runner
(``PR_SET_PDEATHSIG``), the state directory emptied by :func:`plan_mission`, and the
coordinator's and agents' commands from the reallocation and policy-pin options.

Child processes here are tiny Python scripts; every wait polls for an outcome under a
generous ceiling, never a duration."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from ppo_explorer.launch.children import Child, stop_all
from ppo_explorer.launch.mission_plan import build_commands, plan_mission
from ppo_explorer.mission import parse_args
from spectral_allocator.core.mission_store import STORE_FILE

#: Wall seconds: the most any wait here takes on a loaded machine.
CEILING_S = 60


def wait_until(predicate, timeout=CEILING_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return bool(predicate())


def script(tmp_path, name, body):
    """A child script that writes ``NAME.ready`` once its signal handlers are set, then waits."""
    path = tmp_path / f"{name}.py"
    path.write_text(textwrap.dedent(f"""\
        import signal, sys, time
        {body}
        open({str(tmp_path / (name + '.ready'))!r}, "w").close()
        while True:
            time.sleep(0.1)
        """))
    return [sys.executable, str(path)]


#: name -> (what the child does with the stop signals, the exit code stop_all must see).
BEHAVIOURS = {
    "polite": ("signal.signal(signal.SIGINT, lambda *_: sys.exit(0))", 0),
    "deaf_to_sigint": ("signal.signal(signal.SIGINT, signal.SIG_IGN)", -signal.SIGTERM),
    "deaf_to_both": ("signal.signal(signal.SIGINT, signal.SIG_IGN); "
                     "signal.signal(signal.SIGTERM, signal.SIG_IGN)", -signal.SIGKILL),
}


def test_stop_all_escalates_sigint_then_sigterm_then_sigkill(tmp_path):
    children = []
    try:
        for name, (body, _) in BEHAVIOURS.items():
            children.append(Child(name, script(tmp_path, name, body), dict(os.environ), tmp_path))
        assert wait_until(lambda: all((tmp_path / f"{n}.ready").exists() for n in BEHAVIOURS)), \
            "the children never set their signal handlers"
        codes = stop_all(children)
    finally:
        for child in children:
            if child.poll() is None:
                child.process.kill()
                child.process.wait(timeout=CEILING_S)
    assert codes == {name: code for name, (_, code) in BEHAVIOURS.items()}
    assert all(child.poll() is not None for child in children)


def test_a_child_dies_with_its_runner_killed_outright(tmp_path):
    """A runner process that starts a :class:`Child` and is then killed -9: the child gets
    its SIGTERM from the kernel (``PR_SET_PDEATHSIG``), not from any runner code."""
    child_argv = script(tmp_path, "orphan", "")
    runner = tmp_path / "runner.py"
    runner.write_text(textwrap.dedent(f"""\
        import os, sys, time
        from pathlib import Path
        from ppo_explorer.launch.children import Child
        child = Child("orphan", {child_argv!r}, dict(os.environ), Path({str(tmp_path)!r}))
        print(child.process.pid, flush=True)
        while True:
            time.sleep(0.1)
        """))
    process = subprocess.Popen([sys.executable, str(runner)], stdout=subprocess.PIPE, text=True,
                               env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    pid = None
    try:
        pid = int(process.stdout.readline())
        assert wait_until(lambda: (tmp_path / "orphan.ready").exists()), "the child never started"
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=CEILING_S)
        assert wait_until(lambda: not _alive(pid)), f"child {pid} outlived its runner"
    finally:
        process.kill()
        process.wait(timeout=CEILING_S)
        if pid is not None and _alive(pid):
            os.kill(pid, signal.SIGKILL)


def _alive(pid):
    """``pid`` runs (a zombie reaped by init counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def mission_args(tmp_path, small_map, *extra):
    return parse_args(["--robots", "3", "--map", str(small_map), "--victims", "2",
                       "--out", str(tmp_path / "out"), *extra])


def _stale_store(state):
    state.mkdir(parents=True, exist_ok=True)
    stale = [state / (STORE_FILE + suffix) for suffix in ("", "-wal", "-shm")]
    for path in stale:
        path.write_bytes(b"a previous mission")
    (state / "notes.txt").write_text("not the store")
    return stale


@pytest.mark.parametrize("given", [False, True], ids=["default_state_dir", "state_dir_given"])
def test_a_new_mission_empties_the_state_dir_of_the_previous_one(tmp_path, small_map, given):
    state = tmp_path / ("given-state" if given else "out/state")
    stale = _stale_store(state)
    args = mission_args(tmp_path, small_map, *(["--state-dir", str(state)] if given else []))
    plan_mission(args)
    assert args.state_dir == str(state)
    assert [path.name for path in stale if path.exists()] == []
    assert (state / "notes.txt").read_text() == "not the store"   # only the store goes


def test_without_a_new_state_the_store_is_kept(tmp_path, small_map):
    """The multi-host runner's ``new_state=False``: ``--state-dir`` used as given."""
    stale = _stale_store(tmp_path / "kept")
    plan_mission(mission_args(tmp_path, small_map, "--state-dir", str(tmp_path / "kept")),
                 new_state=False)
    assert all(path.read_bytes() == b"a previous mission" for path in stale)


def _commands(tmp_path, small_map, *extra):
    args = mission_args(tmp_path, small_map, *extra)
    plan = plan_mission(args)
    return dict(build_commands(args, plan.starts_xy, "greedy"))


def _parameters(argv):
    return [argv[i + 1] for i, word in enumerate(argv) if word == "-p"]


@pytest.mark.parametrize(("extra", "reallocate", "mode"), [
    ((), "true", "donor"),
    (("--no-reallocate",), "false", "donor"),
    (("--reallocation-mode", "remainder"), "true", "remainder"),
])
def test_the_coordinator_gets_the_reallocation_options(tmp_path, small_map, extra, reallocate, mode):
    parameters = _parameters(_commands(tmp_path, small_map, *extra)["coordinator"])
    assert f"reallocate:={reallocate}" in parameters
    assert f"reallocation_mode:={mode}" in parameters


def test_the_coordinator_gets_balance_by_and_with_time_the_speeds_as_capacities(tmp_path, small_map):
    default = _parameters(_commands(tmp_path, small_map, "--speeds", "2", "1", "1")["coordinator"])
    assert "balance_by:=nodes" in default and not any(p.startswith("capacities:=") for p in default)
    timed = _parameters(_commands(tmp_path, small_map, "--balance-by", "time",
                                  "--speeds", "2", "1", "1")["coordinator"])
    assert "balance_by:=time" in timed and "capacities:=[2.0, 1.0, 1.0]" in timed


def test_every_agent_gets_the_policy_pin_as_a_string(tmp_path, small_map):
    """An all-digit SHA-256 must reach the agents as a string parameter, not an integer."""
    pin = "0123456789" * 6 + "0123"
    commands = _commands(tmp_path, small_map, "--policy-sha256", pin)
    for name in ("robot1", "robot2", "robot3"):
        assert f"policy_sha256:='{pin}'" in _parameters(commands[name])
    assert not any("policy_sha256" in p for p in _parameters(_commands(tmp_path, small_map)["robot1"]))
