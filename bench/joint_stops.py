"""How far each joint design lets a part past the end of its range under a steady load.

The hinge door and the slider of scenes/hinge_slider.yaml (the scene's declared ranges: +-90
degrees, +-50 mm) are driven against their upper stop by a steady torque about the hinge axis or
force along the stroke, for 3 s of simulated time at 1 kHz, with each joint design. The table
gives how far past the stop each one ends. Deterministic (no timing): the same numbers on any machine.

Run: ``.venv/bin/python bench/joint_stops.py`` (prints a Markdown table).
"""

from __future__ import annotations

import math
from pathlib import Path

from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.joints import JOINT_DESIGNS
from virdas_ros.physics.scene_loader import load_scene

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "hinge_slider.yaml"
STEPS = 3000
TORQUES_NM = (0.05, 0.2, 0.5)
FORCES_N = (2.0, 10.0, 30.0)


def past_the_stop(design: str, part: str, joint: str, load: float) -> float:
    """How far the joint's coordinate ends past its upper bound: degrees (hinge) or millimetres (slider)."""
    engine = BulletEngine(load_scene(SCENE), joint_design=design)
    try:
        record = engine.joints[joint]
        for _ in range(STEPS):
            if joint == "post__door":
                engine.apply_wrench(part, [0.0, 0.0, 0.0], [0.0, 0.0, load])
            else:
                engine.apply_wrench(part, [load, 0.0, 0.0], [0.0, 0.0, 0.0])
            if not engine.step().ok:
                return math.nan
        coordinates = engine.joint_coordinates(joint)
        if joint == "post__door":
            return math.degrees(coordinates["rotation_rad"] - record.rotation_range_rad[1])
        return 1000.0 * (coordinates["translation_m"] - record.translation_range_m[1])
    finally:
        engine.close()


def main() -> int:
    print("| design | hinge door past +90 deg at 0.05 / 0.2 / 0.5 N m [deg] | slider past +50 mm at 2 / 10 / 30 N [mm] |")
    print("|---|---|---|")
    for design in JOINT_DESIGNS:
        door = " / ".join(f"{past_the_stop(design, 'door', 'post__door', t):.3f}" for t in TORQUES_NM)
        slider = " / ".join(f"{past_the_stop(design, 'slider', 'rail__slider', f):.3f}" for f in FORCES_N)
        print(f"| {design} | {door} | {slider} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
