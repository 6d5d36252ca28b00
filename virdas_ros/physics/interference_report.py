"""Which interference events a geometric step raises, and the depth each reports (no rclpy).

An engine that stops parts at contact (``InterferenceReporting``: BulletEngine in geometric mode)
says after each step what it stopped; ``core/interference.InterferenceEpisodes`` turns that into
the contact episodes that begin, one event each. The depth an event reports is that of the pose the
hand asks for (``HandInput.targets``), and at least that of the step the engine stopped: the hand
may ask for a pose far deeper than the one step that was cut short.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import cast

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.interference import DEFAULT_EPISODE_GAP_S, InterferenceEpisodes, InterferenceStart
from virdas_ros.physics.interface import InterferenceReporting, PhysicsEngine


class InterferenceReport:
    """The interference episodes of one engine; :meth:`update` after every geometric step."""

    def __init__(self, gap_s: float = DEFAULT_EPISODE_GAP_S) -> None:
        self.episodes = InterferenceEpisodes(gap_s)

    def update(self, engine: PhysicsEngine,
               targets: Mapping[str, tuple[np.ndarray, Rotation]]) -> list[InterferenceStart]:
        """The episodes the engine's last step began, each with the depth [m] of the hand's target for its
        part (``targets``: part -> COM position [m], Rotation); none for an engine without interference."""
        blocked = getattr(engine, "blocked", None)  # not isinstance(InterferenceReporting): 30 us a step
        if blocked is None:
            return []
        reporter = cast(InterferenceReporting, engine)
        starts = []
        for start in self.episodes.update(engine.time, blocked()):
            target = targets.get(start.part)
            if target is not None:
                asked_m = reporter.penetration(start.part, target[0], target[1].as_quat()).get(start.other, 0.0)
                start = dataclasses.replace(start, depth_m=max(start.depth_m, asked_m))
            starts.append(start)
        return starts
