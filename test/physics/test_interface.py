"""The physics engine interface: both engines have every member of the protocol, and the interface, the
checkpoint and the reference engine load without PyBullet or numba."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

from virdas_ros.testing.imports import modules_loaded_by
from virdas_ros.physics import interface
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.interface import InterferenceReporting, PhysicsEngine
from virdas_ros.physics.reference_engine import ReferenceEngine



def protocol_members(protocol: type) -> dict[str, object]:
    """The members a protocol declares: its methods and properties, without the machinery of typing."""
    return {name: value for name, value in vars(protocol).items()
            if not name.startswith("_") and (callable(value) or isinstance(value, property))}


def test_the_protocol_declares_what_the_node_uses():
    members = set(protocol_members(PhysicsEngine))
    assert {"time", "timestep", "part_names", "mode", "joints", "close", "step", "get_state", "set_state", "part2world",
            "com2world", "com_state", "part_states", "part_outputs", "apply_wrench", "apply_wrench_com",
            "command_displacement", "validate_joint", "set_joints", "joint_errors", "joint_coordinates",
            "contacts"} <= members
    assert set(protocol_members(InterferenceReporting)) == {"blocked", "penetration"}


@pytest.mark.parametrize("engine_class", [BulletEngine, ReferenceEngine])
def test_each_engine_has_every_member_of_the_protocol_with_its_parameters(engine_class):
    for name, declared in protocol_members(PhysicsEngine).items():
        assert hasattr(engine_class, name), f"{engine_class.__name__} lacks {name}"
        implemented = getattr(engine_class, name)
        assert isinstance(declared, property) == isinstance(implemented, property), name
        if isinstance(declared, property):
            continue
        wanted = inspect.signature(declared).parameters
        given = inspect.signature(implemented).parameters
        for parameter in wanted.values():
            assert parameter.name in given, f"{engine_class.__name__}.{name} lacks parameter {parameter.name}"
            assert given[parameter.name].default == parameter.default, f"{engine_class.__name__}.{name}({parameter.name})"


def test_engine_instances_satisfy_the_runtime_checkable_protocols(scene_builder):
    parts = [{"name": "frame", "extents": [0.1, 0.1, 0.1], "fixed": True, "collision": "none"},
             {"name": "bob", "extents": [0.04, 0.03, 0.02], "mass_kg": 0.5, "collision": "none",
              "pose": {"position": [0.0, 0.0, 0.5]}}]
    scene = scene_builder(parts, gravity_m_s2=[0.0, 0.0, -9.81])
    bullet, reference = BulletEngine(scene), ReferenceEngine(scene)
    try:
        assert isinstance(bullet, PhysicsEngine) and isinstance(bullet, InterferenceReporting)
        assert isinstance(reference, PhysicsEngine) and not isinstance(reference, InterferenceReporting)
    finally:
        bullet.close()
        reference.close()


def test_the_interface_checkpoint_and_reference_engine_load_without_pybullet_or_numba():
    assert modules_loaded_by(["virdas_ros.physics.interface", "virdas_ros.physics.checkpoint",
                              "virdas_ros.physics.reference_engine", "virdas_ros.physics.factory"]) == []


def test_the_interface_module_imports_no_engine():
    tree = ast.parse(Path(interface.__file__).read_text(encoding="utf-8"))
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert imported <= {"__future__", "math", "collections.abc", "dataclasses", "typing", "numpy",
                        "virdas_ros.core.errors", "virdas_ros.core.joint_motion"}, imported
