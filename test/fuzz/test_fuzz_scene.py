"""Hostile scene files: random YAML structures and mutations of the shipped scenes give a SceneError or a scene, nothing else."""

from __future__ import annotations

import tempfile
from pathlib import Path

import yaml
from hypothesis import given
from hypothesis import strategies as st

from _hostile import COUNTS, fuzz_settings, mutated_bytes, mutated_tree, yaml_values
from virdas_ros.core import scene as scene_module
from virdas_ros.core.errors import SceneError
from virdas_ros.core.scene import SceneSpec, load_scene_spec, parse_scene
from virdas_ros.physics.scene_loader import load_scene_from_spec

SCENES = Path(__file__).resolve().parents[2] / "scenes"
SHIPPED = {path.stem: path for path in sorted(SCENES.glob("*.yaml"))}
SHIPPED_DATA = {name: yaml.safe_load(path.read_text()) for name, path in SHIPPED.items()}
SHIPPED_TEXT = {name: path.read_bytes() for name, path in SHIPPED.items()}
SCHEMA_KEYS = tuple(sorted(set(
    scene_module.TOP_KEYS + scene_module.PART_KEYS + scene_module.POSE_KEYS + scene_module.GROUND_KEYS
    + scene_module.COLLISION_KEYS + scene_module.BOX_KEYS + scene_module.JOINT_KEYS + scene_module.DEFAULT_KEYS
    + ("point", "normal", "direction", "axis", "plane", "part", "a", "b", "offset", "weak", "limits"))))


def parse_or_scene_error(data, base_dir: Path = SCENES) -> SceneSpec | None:
    """The contract: a SceneSpec, or a SceneError with a one-line message naming the source."""
    try:
        return parse_scene(data, source="fuzz.yaml", base_dir=base_dir)
    except SceneError as error:
        text = str(error)
        assert text.startswith("fuzz.yaml: ") and "\n" not in text.strip(), text
        return None


@fuzz_settings(250)
@given(st.dictionaries(st.sampled_from(scene_module.TOP_KEYS + ("junk",)), yaml_values(SCHEMA_KEYS), max_size=8))
def test_random_structures_are_rejected_with_a_scene_error(data) -> None:
    COUNTS["scene: random YAML structures"] += 1
    parse_or_scene_error(data)


@fuzz_settings(350)
@given(st.sampled_from(sorted(SHIPPED_DATA)).flatmap(
    lambda name: st.tuples(st.just(name), mutated_tree(SHIPPED_DATA[name], SCHEMA_KEYS))))
def test_mutated_shipped_scenes_give_a_scene_or_a_scene_error(named) -> None:
    name, data = named
    COUNTS["scene: tree mutations of scenes/*.yaml"] += 1
    spec = parse_or_scene_error(data)
    if spec is not None and name == "peg_in_hole":  # two small meshes: cheap enough to load every time
        try:
            load_scene_from_spec(spec)
        except SceneError:
            pass


@fuzz_settings(150)
@given(st.sampled_from(sorted(SHIPPED_TEXT)).flatmap(lambda name: mutated_bytes(SHIPPED_TEXT[name])))
def test_byte_mutations_of_scene_files_give_a_scene_or_a_scene_error(text: bytes) -> None:
    COUNTS["scene: byte mutations of scenes/*.yaml files"] += 1
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.yaml"
        path.write_bytes(text)
        try:
            load_scene_spec(path)
        except SceneError as error:
            assert str(error).startswith(str(path)), str(error)


def test_the_shipped_scenes_themselves_load() -> None:
    for name, data in SHIPPED_DATA.items():
        assert parse_or_scene_error(data) is not None, name
