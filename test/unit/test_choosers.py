"""Policy specs -> engine policies (:mod:`ppo_explorer.core.choosers`): greedy, a file,
the shipped default; pins checked first; torch only for a file."""

import hashlib
import subprocess
import sys

import pytest
import torch

from ppo_explorer.core import choosers
from ppo_explorer.core.agent_frontier import FrontierPolicyExplorer
from ppo_explorer.core.baselines import TourFollower, greedy
from ppo_explorer.core.growing_maps import FrontierChooser
from ppo_explorer.core.policy import ExplorerPolicy, PolicyError, PolicyExplorer, export_policy

pytestmark = pytest.mark.filterwarnings(r"ignore:`torch\.jit\.\w+` is deprecated:DeprecationWarning")


def test_make_chooser_greedy_a_file_and_the_shipped_default(tmp_path, monkeypatch):
    assert choosers.make_chooser("greedy") == (greedy, "greedy (nearest unexplored node)")
    path = export_policy(ExplorerPolicy(), tmp_path / "fresh.pt")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    chooser, described = choosers.make_chooser(path, expected_sha256=digest.upper())
    assert isinstance(chooser, PolicyExplorer) and chooser.policy.sha256 == digest
    assert described.startswith("LoadedPolicy(") and described.endswith("(SHA-256 pinned)")
    assert torch.get_num_threads() == 1  # one tiny forward per decision: no thread pool
    # None or '' name the shipped policy.
    monkeypatch.setattr(choosers, "default_policy_path", lambda: path)
    for spec in (None, ""):
        assert choosers.make_chooser(spec)[0].policy.path == path


def test_make_chooser_refuses_bad_pins_greedy_pins_and_missing_files(tmp_path):
    with pytest.raises(ValueError, match="policy_sha256: 'abc' is not a hex SHA-256"):
        choosers.make_chooser("greedy", expected_sha256="abc")
    with pytest.raises(ValueError, match="a pin is set but policy_path is 'greedy'"):
        choosers.make_chooser("greedy", expected_sha256="ab" * 32)
    with pytest.raises(ValueError, match="'greedy' is a built-in method, not a policy file"):
        choosers.make_chooser("greedy", allow_greedy=False)
    with pytest.raises(ValueError, match="'planner' is a built-in method, not a policy file"):
        choosers.make_chooser("planner", allow_greedy=False)
    with pytest.raises(ValueError, match="a pin is set but policy_path is 'planner'"):
        choosers.make_chooser("planner", expected_sha256="ab" * 32)
    planner, described = choosers.make_chooser("planner")
    assert isinstance(planner, TourFollower) and described.startswith("planner")
    with pytest.raises(PolicyError, match="none.pt: no such policy file"):
        choosers.make_chooser(tmp_path / "none.pt")


def test_resolve_policy_spec_falls_back_to_greedy_only_when_asked(tmp_path, monkeypatch):
    missing = tmp_path / "explorer.pt"
    monkeypatch.setattr(choosers, "default_policy_path", lambda: missing)
    assert choosers.resolve_policy_spec("greedy") == "greedy"
    named = tmp_path / "a.pt"
    assert choosers.resolve_policy_spec(named, greedy_if_none_shipped=True) == str(named)
    assert choosers.resolve_policy_spec(None) == str(missing)
    assert choosers.resolve_policy_spec("", greedy_if_none_shipped=True) == "greedy"
    missing.write_bytes(b"")
    assert choosers.resolve_policy_spec(None, greedy_if_none_shipped=True) == str(missing)


def test_in_a_building_nobody_mapped_the_default_is_the_frontier_rule_and_a_file_stays_a_file():
    assert choosers.resolve_policy_spec(None, unknown_map=True) == choosers.FRONTIER
    assert choosers.resolve_policy_spec("", greedy_if_none_shipped=True, unknown_map=True) == "frontier"
    chooser, described = choosers.make_chooser("", unknown_map=True)
    assert isinstance(chooser, FrontierChooser) and described.startswith("frontier")
    shipped = choosers.default_policy_path(True)
    assert choosers.resolve_policy_spec(shipped, unknown_map=True) == str(shipped)
    assert isinstance(choosers.make_chooser(shipped, unknown_map=True)[0], FrontierPolicyExplorer)


def test_greedy_agents_start_without_torch():
    # A dozen greedy agents on one small computer: each torch import is ~1.3 s and 150 MB.
    code = ("import sys; import ppo_explorer.nodes.agent; "
            "from ppo_explorer.core.choosers import make_chooser; "
            "make_chooser('greedy'); print('torch' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "False"
