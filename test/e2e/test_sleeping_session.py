"""Idle parts asleep in a live session: a lid resting on the block sleeps, wakes as the carried peg comes near,
and the peg pushes it off."""

from pathlib import Path

import numpy as np
import trimesh
import yaml

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"
# A light 12 mm x 12 mm x 2 mm lid lying on the block's top, overhanging the hole's edge by 2.2 mm:
# the peg going down into the hole presses on its edge.
LID_AT_M = (-0.009, 0.0, 0.021)


def scene_with_a_lid(folder: Path) -> Path:
    data = yaml.safe_load(SCENE.read_text(encoding="utf-8"))
    for part in data["parts"]:
        part["mesh"] = str(SCENE.parent / part["mesh"])
        for index, piece in enumerate((part.get("collision") or {}).get("meshes") or []):
            part["collision"]["meshes"][index] = str(SCENE.parent / piece)
    trimesh.creation.box(extents=[12.0, 12.0, 2.0]).export(str(folder / "lid.obj"))
    data["parts"].append({"name": "lid", "mesh": str(folder / "lid.obj"), "mass_kg": 0.0005, "collision": "box",
                          "pose": {"position": list(LID_AT_M)}})
    data["sleeping"] = {"enabled": True}
    path = folder / "peg_in_hole_lid.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def test_a_sleeping_lid_wakes_as_the_carried_peg_comes_and_is_pushed_off_by_it(ros_graph, tmp_path):
    record = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=scene_with_a_lid(tmp_path), bag=BAG, record=record,
                                       experience_table=tmp_path / "table.json"), ros_graph.context)
    samples = []  # (session time [s], parts asleep) seen while the session runs

    def progress(done_s, total_s):
        engine = graph.nodes["physics"].engine
        samples.append((engine.time, engine.asleep_parts))
    try:
        graph.run(progress=progress)
    finally:
        graph.close()
    session = read_session(record)
    lid = session.part_positions_m["lid"]
    peg = session.part_positions_m["peg"]
    time_s = session.part_time_s
    grasp_s = next(e.time_s for e in session.events if e.kind == "grasped")
    # Asleep while the peg was grasped and carried far from it (samples of the running engine) ...
    asleep_s = [t for t, parts in samples if "lid" in parts and t > grasp_s]
    assert asleep_s, samples
    woke_s = next(t for t, parts in samples if t > asleep_s[0] and "lid" not in parts)
    assert woke_s - asleep_s[0] > 1.0
    # ... not simulated while asleep: its recorded pose does not change by a bit ...
    first_sleep = [t for t in asleep_s if t < woke_s]
    still = (time_s >= first_sleep[0]) & (time_s <= first_sleep[-1])
    assert still.sum() > 50
    assert np.array_equal(lid[still], np.repeat(lid[still][:1], still.sum(), axis=0))
    # ... woken as the peg came near, and pushed off the block top by the peg going down into the hole.
    moved = np.linalg.norm(lid - lid[0], axis=1)
    first_move_s = time_s[np.argmax(moved > 1e-4)]
    assert woke_s <= first_move_s
    assert moved.max() > 5e-3
    at_move = int(np.argmax(moved > 1e-4))
    # the peg's end (15 mm below its centre) is at the lid's top (z = 22 mm) when the lid starts moving
    assert abs(peg[at_move, 2] - 0.015 - 0.022) < 1e-3
    assert np.hypot(*peg[-1, :2]) < 1e-3 and abs(peg[-1, 2] - 0.025) < 1e-3  # and the peg still seats
