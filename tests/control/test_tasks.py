"""Task files: shipped tasks load; every validation error names file, action index and field."""

from __future__ import annotations

import textwrap

import pytest

from robodress.control.tasks import load_task, shipped_tasks
from robodress.errors import ConfigError

GOOD = """
name: t
scene: sleeve
start_pose: start
poses:
  start: {r_elbow: 1.0}
  above: {r_elbow: 1.2}
grips: [{effector: l_clamp, feature: armhole}]
actions:
  - {type: grip, effector: l_clamp, feature: armhole}
  - {type: track, poses: [above]}
  - {type: align, effector: r_hand, feature: armhole, target: armhole_target, step: 0.007}
  - {type: idle, seconds: 0.5}
"""


def write(tmp_path, text):
    path = tmp_path / "task.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def test_a_good_task_loads(tmp_path):
    task = load_task(write(tmp_path, GOOD))
    assert [a.type for a in task.actions] == ["grip", "track", "align", "idle"]
    assert task.actions[2].step == 0.007 and task.cloth_source == "sim"


def test_every_shipped_task_loads():
    names = shipped_tasks()
    assert {"sleeve", "assist"} <= set(names)
    for name in names:
        assert load_task(name).name == name


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (("step: 0.007", "step: 0.5"), "actions[2].step"),
        (("seconds: 0.5", "seconds: -1"), "actions[3].seconds"),
        (("type: idle", "type: dance"), "actions[3].type"),
        (
            ("feature: armhole}\n  - {type: track", "featur: armhole}\n  - {type: track"),
            "actions[0]",
        ),
        (("scene: sleeve", "scene: kitchen"), "scene"),
        (("poses: [above]", "poses: [below]"), "actions[1]"),
        (("scene: sleeve", "scene: sleeve\ncamera: {prior_gain: 2}"), "camera.prior_gain"),
        (("scene: sleeve", "scene: sleeve\ncamera: {prior_vertices: 10}"), "camera"),
        (
            ("scene: sleeve", "scene: sleeve\ncamera: {markers: {spacing: 0.04, radius: 0.03}}"),
            "camera.markers",
        ),
        (("scene: sleeve", "scene: sleeve\ncamera: {markers: {colours: 9}}"), "colours"),
    ],
)
def test_validation_errors_name_the_file_and_field(tmp_path, edit, field):
    path = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ConfigError) as err:
        load_task(path)
    assert str(path) in str(err.value)
    assert field in str(err.value)


def test_unknown_task_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="sleeve"):
        load_task("no_such_task")


def test_bad_yaml_is_reported(tmp_path):
    path = write(tmp_path, "name: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_task(path)


def test_every_shipped_task_resolves_on_its_rig_and_scene(rig):
    from robodress.control.task_check import check_task, task_world

    for name in shipped_tasks():
        task = load_task(name)
        check_task(task, None, rig)
        world = task_world(task)
        assert task.success.feature in world.garment.features
        assert (task.scene == "assist") == bool(world.body_points), name


def test_a_pose_outside_a_joint_range_is_refused_not_clipped(rig):
    from robodress.control.task_check import check_task

    task = load_task("sleeve")
    j = rig.joints[rig.joint_index("r_elbow")]
    for value in (j.upper + 1e-3, j.lower - 1e-3):
        poses = {**task.poses, "dress": {**task.poses["dress"], "r_elbow": value}}
        bad = task.model_copy(update={"poses": poses})
        with pytest.raises(ConfigError, match=r"poses\.dress\.r_elbow: .* outside the joint's"):
            check_task(bad, None, rig)
    edge = {**task.poses, "dress": {**task.poses["dress"], "r_elbow": j.upper}}
    check_task(task.model_copy(update={"poses": edge}), None, rig)  # the range's ends are in it


def test_verbose_counts_before_and_after_the_subcommand():
    from robodress.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["sim", "sleeve"]).verbose == 0
    assert parser.parse_args(["-v", "sim", "sleeve"]).verbose == 1
    assert parser.parse_args(["sim", "sleeve", "-vv"]).verbose == 2
    assert parser.parse_args(["run", "--hw", "x", "--task", "y", "-v"]).verbose == 1
