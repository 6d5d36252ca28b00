"""Physics checkpoints: an engine's state and joints written, read back into a fresh engine, and refused when unusable."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.checkpoint import (
    Checkpoint, CheckpointError, Checkpointer, read_checkpoint, resume_engine, scene_digest, write_checkpoint,
)
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.scene_loader import load_scene

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
HINGE_SLIDER = SCENES_DIR / "hinge_slider.yaml"


def moved_engine() -> BulletEngine:
    """The hinge-slider scene after 0.2 s with the slider pushed along its rail and the door pushed round."""
    engine = BulletEngine(load_scene(HINGE_SLIDER))
    for _ in range(200):
        engine.apply_wrench_com("slider", [2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        engine.apply_wrench_com("door", [0.0, 0.5, 0.0], [0.0, 0.0, 0.0])
        engine.step(1)
    return engine


def test_a_fresh_engine_resumes_exactly_where_the_checkpoint_was_taken(tmp_path):
    engine = moved_engine()
    digest = scene_digest(HINGE_SLIDER)
    path = tmp_path / "physics.checkpoint.json"
    write_checkpoint(path, Checkpoint(digest, engine.get_state(), tuple(engine.joints.values()), 12.5, 1.7e9))
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # the temporary file was renamed, none left

    checkpoint = read_checkpoint(path, digest)
    assert checkpoint.time_origin_s == 12.5 and checkpoint.written_wall_s == 1.7e9
    resumed = BulletEngine(load_scene(HINGE_SLIDER))
    scene_start = resumed.get_state()
    resumed.set_state(checkpoint.state)
    resumed.set_joints(checkpoint.joints)
    before, after = engine.get_state(), resumed.get_state()
    assert after.time_s == pytest.approx(0.2)
    # JSON keeps every float exactly (repr round trip): the resumed state is the saved one.
    np.testing.assert_array_equal(after.positions_m, before.positions_m)
    np.testing.assert_array_equal(after.linear_m_s, before.linear_m_s)
    np.testing.assert_allclose(after.quaternions_xyzw, before.quaternions_xyzw, atol=1e-12)
    slider = before.names.index("slider")
    assert before.positions_m[slider, 0] - scene_start.positions_m[slider, 0] > 0.005  # it had moved
    assert set(resumed.joints) == set(engine.joints) and resumed.joints
    for name, joint in engine.joints.items():
        restored = resumed.joints[name]
        assert (restored.type, restored.parent, restored.child) == (joint.type, joint.parent, joint.child)
        assert restored.translation_range_m == joint.translation_range_m
        assert restored.rotation_range_rad == joint.rotation_range_rad

    # And both go on alike: the same pushes for 0.1 s more land both engines in the same place.
    for e in (engine, resumed):
        for _ in range(100):
            e.apply_wrench_com("slider", [2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            e.step(1)
    np.testing.assert_allclose(resumed.get_state().positions_m, engine.get_state().positions_m, atol=2e-4)


def test_unbounded_joint_ranges_survive_the_json(tmp_path):
    engine = BulletEngine(load_scene(HINGE_SLIDER))
    joint = JointDef.make("free_spin", "revolute", "world", "door", axis_point_m=[0.0, 0.0, 0.0],
                          axis_direction=[0.0, 0.0, 1.0], rotation_range_rad=(-math.inf, 1.0),
                          translation_range_m=(-0.01, 0.02))
    digest = scene_digest(HINGE_SLIDER)
    write_checkpoint(tmp_path / "c.json", Checkpoint(digest, engine.get_state(), (joint,), 0.0, 0.0))
    assert "Infinity" not in (tmp_path / "c.json").read_text()  # strict JSON, readable by any tool
    (restored,) = read_checkpoint(tmp_path / "c.json", digest).joints
    assert restored.rotation_range_rad == (-math.inf, 1.0)
    assert restored.translation_range_m == (-0.01, 0.02)
    np.testing.assert_array_equal(restored.axis_direction, joint.axis_direction)


@pytest.mark.parametrize("damage, expected", [
    (lambda text: text[: len(text) // 2], "unreadable checkpoint"),
    (lambda text: "[]", "not a virdas-physics-checkpoint/1 file"),
    (lambda text: text.replace('"parts"', '"bodies"'), "damaged checkpoint (KeyError"),
    (lambda text: re.sub(r'"time_s": [0-9.e+-]+', '"time_s": "nan"', text), "non-finite"),
    (lambda text: b"\xff\xfe".decode("latin-1") + text, "unreadable checkpoint"),
])
def test_a_damaged_checkpoint_is_refused_in_one_line(tmp_path, damage, expected):
    engine = moved_engine()
    digest = scene_digest(HINGE_SLIDER)
    path = tmp_path / "c.json"
    write_checkpoint(path, Checkpoint(digest, engine.get_state(), (), 0.0, 0.0))
    text = json.dumps(json.loads(path.read_text()))
    assert '"time_s": 0.2' in text
    path.write_text(damage(text), encoding="latin-1")
    with pytest.raises(CheckpointError) as error:
        read_checkpoint(path, digest)
    assert expected in str(error.value) and "\n" not in str(error.value)


def test_a_checkpoint_of_another_scene_file_or_none_at_all_is_refused(tmp_path):
    engine = moved_engine()
    write_checkpoint(tmp_path / "c.json", Checkpoint(scene_digest(HINGE_SLIDER), engine.get_state(), (), 0.0, 0.0))
    with pytest.raises(CheckpointError, match="another scene file"):
        read_checkpoint(tmp_path / "c.json", scene_digest(SCENES_DIR / "peg_in_hole.yaml"))
    with pytest.raises(CheckpointError, match="no checkpoint"):
        read_checkpoint(tmp_path / "missing.json", scene_digest(HINGE_SLIDER))


def test_resuming_restores_a_fresh_checkpoint_and_says_so(tmp_path):
    engine = moved_engine()
    digest, path = scene_digest(HINGE_SLIDER), tmp_path / "c.json"
    write_checkpoint(path, Checkpoint(digest, engine.get_state(), tuple(engine.joints.values()), 12.5, 1000.0))
    resumed = BulletEngine(load_scene(HINGE_SLIDER))
    outcome = resume_engine(resumed, path, digest, 60.0, 1000.25)
    assert outcome.found and outcome.checkpoint is not None and outcome.age_s == pytest.approx(0.25)
    assert outcome.note.startswith(f"resumed from checkpoint {path} (0.25 s old): engine time 0.200 s, joints [")
    np.testing.assert_array_equal(resumed.get_state().positions_m, engine.get_state().positions_m)
    assert set(resumed.joints) == set(engine.joints)
    # a clock set back (the wall time before the writing) is an age of 0, not a negative one
    assert resume_engine(BulletEngine(load_scene(HINGE_SLIDER)), path, digest, 60.0, 900.0).age_s == 0.0


def test_without_a_usable_checkpoint_the_engine_stays_as_the_scene_has_it(tmp_path):
    engine = moved_engine()
    digest, path = scene_digest(HINGE_SLIDER), tmp_path / "c.json"
    missing = resume_engine(engine, path, digest, 60.0, 0.0)
    assert (missing.found, missing.checkpoint) == (False, None)
    assert missing.note == f"no checkpoint at {path}: starting from the scene"
    write_checkpoint(path, Checkpoint(digest, engine.get_state(), (), 0.0, 1000.0))
    fresh = BulletEngine(load_scene(HINGE_SLIDER))
    scene_state = fresh.get_state()
    old = resume_engine(fresh, path, digest, 60.0, 1100.0)
    assert old.found and old.checkpoint is None
    assert old.note == (f"not resuming: {path}: 100.0 s old, more than checkpoint_max_age_s 60 s; "
                        "starting from the scene")
    # a checkpoint of the same file whose parts the engine does not have: refused, the engine put back
    state = engine.get_state()
    renamed = type(state)(state.time_s, tuple(f"x_{name}" for name in state.names), state.positions_m,
                          state.quaternions_xyzw, state.linear_m_s, state.angular_rad_s)
    write_checkpoint(path, Checkpoint(digest, renamed, (), 0.0, 1000.0))
    refused = resume_engine(fresh, path, digest, 60.0, 1000.0)
    assert refused.found and refused.checkpoint is None
    assert refused.note.startswith(f"not resuming from {path}: ") and refused.note.endswith("; starting from the scene")
    after = fresh.get_state()
    assert after.time_s == scene_state.time_s
    np.testing.assert_array_equal(after.positions_m, scene_state.positions_m)
    assert fresh.joints.keys() == BulletEngine(load_scene(HINGE_SLIDER)).joints.keys()


def test_the_checkpointer_writes_once_a_period_and_resumes_from_what_it_wrote(tmp_path):
    engine = moved_engine()
    path = tmp_path / "c.json"
    checkpoints = Checkpointer(path, HINGE_SLIDER, 0.1)
    assert checkpoints.scene_sha256 == scene_digest(HINGE_SLIDER)
    assert checkpoints.write_due(engine, 3.0, 50.0, 1000.0) and path.exists()
    assert not checkpoints.write_due(engine, 3.0, 50.05, 1000.05)  # within the period
    assert checkpoints.write_due(engine, 3.0, 50.1, 1000.1)
    assert read_checkpoint(path, checkpoints.scene_sha256).written_wall_s == pytest.approx(1000.1)
    resumed = BulletEngine(load_scene(HINGE_SLIDER))
    outcome = checkpoints.resume(resumed, 60.0, 1000.6)
    assert outcome.checkpoint is not None and outcome.checkpoint.time_origin_s == 3.0
    assert outcome.age_s == pytest.approx(0.5)
    np.testing.assert_array_equal(resumed.get_state().positions_m, engine.get_state().positions_m)
    # a failed write is tried again a period later, not at every step
    blocked = Checkpointer(tmp_path / "file" / "c.json", HINGE_SLIDER, 0.1)
    (tmp_path / "file").write_text("a file where the folder should be")
    with pytest.raises(OSError):
        blocked.write_due(engine, 0.0, 10.0, 0.0)
    assert not blocked.write_due(engine, 0.0, 10.05, 0.0)
