"""The delay-aware clamp: a coupling that reacts to stale part states stays stable."""

from collections import deque

import numpy as np
import pytest

from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.stiffness import PartHistory, StiffnessConfig, StiffnessController

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def delayed_loop(loop_delay_s: float, clamp_delay_s: float, mass_kg: float = 0.018, stiffness_n_per_m: float = 1000.0,
                 duration_s: float = 3.0) -> float:
    """Largest distance [m] of a point mass from the hand's target when the controller, updated
    every 10 ms, sees the part ``loop_delay_s`` late and holds its force for 10 ms (1 ms physics)."""
    table = ExperienceTable()
    controller = StiffnessController(table, StiffnessConfig(timestep_s=0.001, loop_delay_s=clamp_delay_s,
                                                            tuning_enabled=False))
    # A stiff history spring, which the grasp selects: the clamp must bring it down to what
    # this loop can carry.
    controller.set_history("part", PartHistory(h1_n_per_m=stiffness_n_per_m))
    state = controller.grasp("part", mass_kg, mass_kg * 1e-5, (np.zeros(3), IDENTITY), (np.zeros(3), IDENTITY),
                             False, 0.0)
    assert state.force.stiffness == pytest.approx(stiffness_n_per_m) or state.force.clamp_active
    position, velocity = np.zeros(3), np.zeros(3)
    seen = deque([(0.0, position.copy(), velocity.copy())])
    force = np.zeros(3)
    hand = np.array([0.01, 0.0, 0.0])  # a 10 mm step of the hand
    worst_m = 0.0
    for step in range(int(duration_s / 0.001)):
        t = step * 0.001
        seen.append((t, position.copy(), velocity.copy()))
        if step % 10 == 0 and step > 0:
            while len(seen) > 1 and seen[1][0] <= t - loop_delay_s:
                seen.popleft()
            _, stale_position, stale_velocity = seen[0]
            command = controller.update(t, (hand, IDENTITY), (stale_position, IDENTITY),
                                        np.concatenate([np.zeros(3), stale_velocity]), False)
            force = command.force_world_n
        velocity = velocity + 0.001 * force / mass_kg
        position = position + 0.001 * velocity
        worst_m = max(worst_m, float(np.linalg.norm(position - hand)))
        if not np.isfinite(worst_m) or worst_m > 10.0:
            return float("inf")
    return worst_m


@pytest.mark.parametrize("loop_delay_s", [0.01, 0.02, 0.04])
def test_clamping_for_the_loop_delay_keeps_the_coupling_stable(loop_delay_s):
    assert delayed_loop(loop_delay_s, clamp_delay_s=loop_delay_s) < 0.02  # settles, overshoot < 10 mm


def test_without_the_delay_clamp_the_same_loop_diverges():
    assert delayed_loop(0.04, clamp_delay_s=0.0) == float("inf")
