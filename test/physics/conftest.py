"""Fixtures for the physics tests: small scenes built in tmp_path from trimesh primitives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from virdas_ros.core.scene import parse_scene
from virdas_ros.physics.scene_loader import LoadedScene, load_scene_from_spec

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"


def write_box(folder: Path, name: str, extents_m) -> str:
    path = folder / f"{name}.obj"
    trimesh.creation.box(extents=extents_m).export(str(path))
    return path.name


def build_scene(folder: Path, parts: list[dict], **top) -> LoadedScene:
    """A scene from part dicts (``extents`` [m] makes a box mesh); other keys as in the scene format."""
    entries = []
    for part in parts:
        part = dict(part)
        extents = part.pop("extents", None)
        if extents is not None:
            part["mesh"] = write_box(folder, part["name"], extents)
        entries.append(part)
    data = {"units": "m", "ground": False, "gravity_m_s2": [0.0, 0.0, 0.0], **top, "parts": entries}
    return load_scene_from_spec(parse_scene(data, source="test scene", base_dir=folder))


@pytest.fixture
def scene_builder(tmp_path):
    return lambda parts, **top: build_scene(tmp_path, parts, **top)


@pytest.fixture
def rng():
    return np.random.default_rng(20030701)
