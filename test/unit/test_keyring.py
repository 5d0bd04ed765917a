"""The mission keyring: who may say what, and that nothing else is believed."""

from __future__ import annotations

import json
import os
import stat

import pytest

from spectral_allocator.core.keyring import (
    KEYRING_FILE,
    Keyring,
    Refused,
    create_keyring,
    members,
    split_seal,
)
from spectral_allocator.keyring import main as keyring_main

TEAM = {"coordinator": "coordinator", "world": "world", "robot1": "agent", "robot2": "agent"}


@pytest.fixture
def folder(tmp_path):
    return create_keyring(tmp_path / "keys", TEAM)


def test_the_folder_and_every_private_key_are_owner_only(folder):
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    for name in TEAM:
        assert stat.S_IMODE((folder / f"{name}.key").stat().st_mode) == 0o600
    document = json.loads((folder / KEYRING_FILE).read_text())
    assert sorted(document["members"]) == sorted(TEAM)
    assert "private" not in (folder / KEYRING_FILE).read_text()


def test_a_sealed_message_opens_to_its_body_and_signer(folder):
    signer = Keyring.load(folder, own="robot1").signer()
    verifier = Keyring.load(folder).verifier("progress", ("agent",))
    text = signer.seal("progress", '{"robot":"robot1","seq":1}')
    assert verifier.open(text) == ("robot1", '{"robot":"robot1","seq":1}')


@pytest.mark.parametrize("tamper, reason", [
    (lambda text: text.split("\n", 1)[1], "unsigned"),                                  # seal dropped
    (lambda text: text.replace('"seq":1', '"seq":2'), "bad signature"),                # body altered
    (lambda text: text.replace(" robot1 ", " robot2 ", 1), "bad signature"),           # signer swapped
    (lambda text: text.replace(" robot1 ", " stranger ", 1), "unknown signer"),
    (lambda text: text[:12] + "x" + text[13:], None),                                   # counter or name
])
def test_an_altered_or_foreign_message_is_refused_with_its_reason(folder, tamper, reason):
    signer = Keyring.load(folder, own="robot1").signer()
    verifier = Keyring.load(folder).verifier("progress", ("agent",))
    text = tamper(signer.seal("progress", '{"robot":"robot1","seq":1}'))
    with pytest.raises(Refused) as refused:
        verifier.open(text)
    if reason is not None:
        assert refused.value.reason == reason


def test_a_member_may_publish_only_where_its_role_may(folder):
    robot = Keyring.load(folder, own="robot1").signer()
    allocations = Keyring.load(folder).verifier("allocation", ("coordinator",))
    with pytest.raises(Refused, match="not allowed.*'robot1' \\(agent\\) may not publish"):
        allocations.open(robot.seal("allocation", "{}"))


def test_a_message_signed_for_one_topic_does_not_open_on_another(folder):
    robot = Keyring.load(folder, own="robot1").signer()
    heartbeats = Keyring.load(folder).verifier("heartbeat", ("agent",))
    with pytest.raises(Refused, match="bad signature"):
        heartbeats.open(robot.seal("progress", '{"robot":"robot1"}'))


def test_a_replay_is_refused_and_the_signers_next_message_is_not(folder):
    robot = Keyring.load(folder, own="robot1").signer()
    verifier = Keyring.load(folder).verifier("progress", ("agent",))
    first, second = robot.seal("progress", "a"), robot.seal("progress", "b")
    assert verifier.open(first)[1] == "a"
    assert verifier.open(second)[1] == "b"
    with pytest.raises(Refused, match="replay"):
        verifier.open(first)
    with pytest.raises(Refused, match="replay"):
        verifier.open(second)
    assert verifier.open(robot.seal("progress", "c"))[1] == "c"


def test_a_restarted_signer_goes_on_past_its_earlier_counters(folder):
    verifier = Keyring.load(folder).verifier("heartbeat", ("agent",))
    verifier.open(Keyring.load(folder, own="robot2").signer().seal("heartbeat", "before"))
    restarted = Keyring.load(folder, own="robot2").signer()
    assert verifier.open(restarted.seal("heartbeat", "after")) == ("robot2", "after")


def test_another_missions_keyring_does_not_verify_here(folder, tmp_path):
    other = create_keyring(tmp_path / "other", TEAM)
    forged = Keyring.load(other, own="coordinator").signer().seal("allocation", "{}")
    with pytest.raises(Refused, match="bad signature"):
        Keyring.load(folder).verifier("allocation", ("coordinator",)).open(forged)


def test_loading_names_each_problem(folder, tmp_path):
    with pytest.raises(ValueError, match="no keyring here"):
        Keyring.load(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="'evil' is not a member"):
        Keyring.load(folder, own="evil")
    os.chmod(folder / "robot1.key", 0o644)
    with pytest.raises(ValueError, match="readable by its owner only"):
        Keyring.load(folder, own="robot1")
    os.chmod(folder / "robot1.key", 0o600)
    (folder / "robot1.key").write_bytes((folder / "robot2.key").read_bytes())
    with pytest.raises(ValueError, match="does not match 'robot1'"):
        Keyring.load(folder, own="robot1")
    (folder / KEYRING_FILE).write_text("{not json")
    with pytest.raises(ValueError, match="unreadable keyring"):
        Keyring.load(folder)
    with pytest.raises(ValueError, match="already holds a keyring"):
        create_keyring(folder, TEAM)


@pytest.mark.parametrize("text", ["SAS1 robot1 12 short\nbody", "SAS1 robot1\nbody", "SAS1 " + "x" * 300,
                                  "SAS1 robot1 notanumber " + "A" * 86 + "\nbody"])
def test_a_malformed_seal_is_refused_not_read(text):
    with pytest.raises(Refused, match="malformed"):
        split_seal(text)


def test_the_command_makes_a_fleets_keyring_and_refuses_a_name_twice(tmp_path, capsys):
    assert keyring_main(["--out", str(tmp_path / "fleet"), "--robots", "r1,r2", "--no-world"]) == 0
    loaded = Keyring.load(tmp_path / "fleet")
    assert {name: m.role for name, m in loaded.members.items()} == \
        {"coordinator": "coordinator", "r1": "agent", "r2": "agent", "launcher": "launcher"}
    assert keyring_main(["--out", str(tmp_path / "fleet"), "--robots", "r1"]) == 2
    assert "already holds a keyring" in capsys.readouterr().err
    with pytest.raises(ValueError, match="'world' is named twice"):
        members(["world"], coordinators=["coordinator"], world=True, launcher=False)
