"""The RViz configuration for a team's own robot names (ppo_explorer.rviz_config)."""

import pytest
import yaml

from ppo_explorer.rviz_config import TAB10, main, team_config
from spectral_allocator.ros import topics


def groups(config):
    return [d for d in config["Visualization Manager"]["Displays"] if d.get("Class") == "rviz_common/Group"]


def test_one_group_per_robot_with_its_topics_and_colour_and_the_team_displays_kept():
    shipped = team_config(["robot1", "robot2", "robot3", "robot4"])
    config = team_config(["tb3_0", "scout"])
    assert [g["Name"] for g in groups(config)] == ["tb3_0", "scout"]

    def team(of):
        return [d["Name"] for d in of["Visualization Manager"]["Displays"]
                if d["Class"] != "rviz_common/Group"]

    assert team(config) == team(shipped)
    scout = {d["Name"]: d for d in groups(config)[1]["Displays"]}
    assert {name: d["Topic"]["Value"] for name, d in scout.items()} == {
        "pose": "/scout/pose", "goal": "/scout/goal_pose", "plan": "/scout/plan", "tour": "/scout/tour",
        "scan": "/scout/scan"}
    assert scout["pose"]["Color"] == TAB10[1]
    # Every robot topic drawn is one of the topic table's, with its QoS's durability.
    table = {t.name: t for t in topics.ROBOT_TOPICS}
    for display in scout.values():
        topic = table[display["Topic"]["Value"].split("/", 2)[2]]
        assert (display["Topic"]["Durability Policy"] == "Transient Local") == topic.latched


@pytest.mark.parametrize("pose_type, cls, topic, durability", [
    ("pose_with_covariance", "rviz_default_plugins/PoseWithCovariance", "/a/amcl_pose", "Transient Local"),
    ("odometry", "rviz_default_plugins/Odometry", "/a/odometry/filtered", "Volatile")])
def test_the_pose_display_follows_the_localisation(pose_type, cls, topic, durability):
    pose = next(d for d in groups(team_config(["a"], pose_type))[0]["Displays"] if d["Name"] == "pose")
    drawn = (pose["Class"], pose["Topic"]["Value"], pose["Topic"]["Durability Policy"])
    assert drawn == (cls, topic, durability)


def test_bad_names_are_refused_naming_them_and_the_file_is_written(tmp_path, capsys):
    with pytest.raises(ValueError, match="must be unique ROS name tokens"):
        team_config(["a", "a"])
    with pytest.raises(ValueError, match="must be unique ROS name tokens"):
        team_config(["1robot"])
    out = tmp_path / "team.rviz"
    assert main(["--names", "r1", "r2", "r3", "--out", str(out)]) == 0
    assert [g["Name"] for g in groups(yaml.safe_load(out.read_text()))] == ["r1", "r2", "r3"]
    with pytest.raises(SystemExit):
        main(["--names", "bad-name", "--out", str(out)])
    assert "must be unique ROS name tokens" in capsys.readouterr().err
