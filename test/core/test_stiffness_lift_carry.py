"""The tuned stiffness of a light part behind a delayed loop does not ratchet down (lift, carry, hold).

An 18 g peg (the peg-in-hole scene's) is driven by the controller through a point mass stepped at
1 kHz; the controller updates at 100 Hz from part states 10 to 40 ms old, holds each wrench until
the next update and the weight is carried (gravity compensation, as the stiffness node adds it).
The hand lifts 4 cm in 1 s (minimum jerk), holds, carries 5 cm sideways in 1.5 s, holds, and comes
back the same way. A band that read the follower's lead while the hand brakes (and, with a delay,
the part running ahead of its stale state) as "too stiff" would ratchet Cf down trip after trip (from
the table's 8.4 N/m towards 0.6 N/m at 40 ms), and a stall of the part states that wrote the
momentary clamp limit into the tuned stiffness would take it to the floor: both are checked here.
"""

import dataclasses
from collections import deque

import numpy as np
import pytest

from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.stiffness import (
    PartHistory,
    StiffnessConfig,
    StiffnessController,
    evaluate_band,
    settled_evaluation,
)

MASS_KG = 0.018
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
GRAVITY = np.array([0.0, 0.0, -9.81])
START = np.array([0.05, 0.0, 0.015])
LIFT_M, CARRY_M = 0.04, 0.05
CYCLE_S = 4.5
PHYSICS_STEP_S = 0.001
UPDATE_EVERY = 10  # 100 Hz of hand poses


def _min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def hand_at(t_s: float) -> np.ndarray:
    """0.2 s still, lift in 1 s, 0.5 s hold, carry in 1.5 s, 1.3 s hold; the next cycle goes back."""
    cycle, t = divmod(t_s, CYCLE_S)
    up, across = LIFT_M * _min_jerk((t - 0.2) / 1.0), CARRY_M * _min_jerk((t - 1.7) / 1.5)
    if int(cycle) % 2 == 1:  # back: carry back, then lower
        across, up = CARRY_M * (1 - _min_jerk((t - 0.2) / 1.5)), LIFT_M * (1 - _min_jerk((t - 2.2) / 1.0))
    return START + np.array([across, 0.0, up])


def hold_ends_s(duration_s: float) -> list[float]:
    """Times at the end of every hold, when the peg must have settled on the hand's target."""
    ends = []
    for k in range(int(duration_s / CYCLE_S)):
        ends += [k * CYCLE_S + 1.7, k * CYCLE_S + 4.5 - 0.01] if k % 2 == 0 else [k * CYCLE_S + 2.2, k * CYCLE_S + 4.5 - 0.01]
    return ends


def lift_carry(delay_s: float, duration_s: float = 2 * CYCLE_S, history_n_per_m: float | None = None,
               stalls: tuple[tuple[float, float], ...] = (), measured_delay: bool = False):
    """Run the loop; returns the per-update records (t, Cf tuned, Cf used, band, part position, hand position)."""
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=PHYSICS_STEP_S, loop_delay_s=delay_s))
    if history_n_per_m is not None:
        controller.set_history("peg", PartHistory(h1_n_per_m=history_n_per_m))
    position, velocity = START.copy(), np.zeros(3)
    seen = deque([(0.0, position.copy(), velocity.copy())])
    controller.grasp("peg", MASS_KG, MASS_KG * 1e-6, (position, IDENTITY), (hand_at(0.0), IDENTITY), False, 0.0)
    force = -MASS_KG * GRAVITY  # held up (by the table) until the first wrench
    estimates: deque[tuple[float, float]] = deque()
    records = []
    for step in range(1, round(duration_s / PHYSICS_STEP_S) + 1):
        t_s = step * PHYSICS_STEP_S
        if step % UPDATE_EVERY == 0:
            if not any(start <= t_s < end for start, end in stalls):  # a stall: no new part state
                while len(seen) > 1 and seen[1][0] <= t_s - delay_s + 1e-12:
                    seen.popleft()
            seen_t_s, seen_position, seen_velocity = seen[0]
            if measured_delay:  # as the node measures it: age + interval, the largest of the last second
                estimates.append((t_s, max(0.02, t_s - seen_t_s + 0.01)))
                while estimates[0][0] < t_s - 1.0:
                    estimates.popleft()
                controller.config = dataclasses.replace(controller.config, loop_delay_s=max(e for _, e in estimates))
            command = controller.update(t_s, (hand_at(t_s), IDENTITY), (seen_position, IDENTITY),
                                        np.concatenate([np.zeros(3), seen_velocity]), False)
            force = command.force_world_n - MASS_KG * GRAVITY  # the node adds the weight the hand carries
            state = command.state
            records.append((t_s, state.force.stiffness, state.force.stiffness_used, state.force.band,
                            position.copy(), hand_at(t_s)))
        velocity = velocity + PHYSICS_STEP_S * (force + MASS_KG * GRAVITY) / MASS_KG
        position = position + PHYSICS_STEP_S * velocity
        seen.append((t_s, position.copy(), velocity.copy()))
    return records


def _report(label, records):
    error_mm = [1e3 * np.linalg.norm(r[4] - r[5]) for r in records]
    bands = {b: sum(r[3] == b for r in records) for b in ("below", "in", "above")}
    print(f"\n{label}: Cf tuned {records[0][1]:.3g} -> {records[-1][1]:.3g} N/m (min {min(r[1] for r in records):.3g}), "
          f"used {records[0][2]:.3g} -> {records[-1][2]:.3g} (min {min(r[2] for r in records):.3g}); |x - hand| max "
          f"{max(error_mm):.2f} mm; peak z {max(r[4][2] for r in records):.4f} m; bands {bands}")


# Stated limits: the tuned Cf never falls by more than one lowering step (x0.8) below its start; the
# peg is never more than FOLLOW_MM from the hand's target, overshoots the lift by at most
# OVERSHOOT_MM and is within SETTLED_MM of it at the end of every hold.
FOLLOW_MM = {0.01: 1.5, 0.02: 2.5, 0.04: 4.5}
OVERSHOOT_MM = {0.01: 1.0, 0.02: 1.5, 0.04: 3.0}
SETTLED_MM = 0.5


@pytest.mark.parametrize("delay_s", [0.01, 0.02, 0.04])
def test_cf_holds_and_the_peg_follows_the_lift_and_the_carry(delay_s: float) -> None:
    duration_s = 4 * CYCLE_S
    records = lift_carry(delay_s, duration_s)
    _report(f"{delay_s * 1e3:.0f} ms", records)
    start_tuned, start_used = records[0][1], records[0][2]
    assert min(r[1] for r in records) >= 0.8 * start_tuned
    assert min(r[2] for r in records) >= 0.8 * start_used
    assert max(np.linalg.norm(r[4] - r[5]) for r in records) <= FOLLOW_MM[delay_s] * 1e-3
    assert max(r[4][2] for r in records) <= START[2] + LIFT_M + OVERSHOOT_MM[delay_s] * 1e-3
    by_time = {round(r[0], 2): r for r in records}
    for t_s in hold_ends_s(duration_s):
        record = by_time[round(t_s, 2)]
        assert np.linalg.norm(record[4] - record[5]) <= SETTLED_MM * 1e-3, t_s


@pytest.mark.parametrize("stiffness_n_per_m", [1.0, 0.5])
def test_a_soft_spring_below_the_clamp_is_not_lowered_by_its_own_lag(stiffness_n_per_m: float) -> None:
    records = lift_carry(0.01, 4 * CYCLE_S, history_n_per_m=stiffness_n_per_m)
    _report(f"10 ms, history {stiffness_n_per_m} N/m", records)
    assert not any(r[3] == "above" for r in records)
    assert min(r[1] for r in records) >= 0.8 * stiffness_n_per_m


def test_stalled_part_states_do_not_write_the_clamp_into_the_tuned_stiffness() -> None:
    stalls = tuple((t, t + 0.15) for t in np.arange(0.5, 4 * CYCLE_S, 1.3))
    records = lift_carry(0.02, 4 * CYCLE_S, stalls=stalls, measured_delay=True)
    _report("20 ms, 150 ms stalls every 1.3 s, measured delay", records)
    assert min(r[1] for r in records) >= 0.8 * records[0][1]
    # the clamp follows the measured delay down during a stall and back up after it
    # (tau = the 10 ms update interval + the 20 ms delay at the start)
    assert records[0][2] == pytest.approx(0.25 * MASS_KG / (0.01 + 0.02) ** 2)
    assert min(r[2] for r in records) < 0.2 * records[0][2]


def test_above_the_band_while_clamped_leaves_the_stiffness_to_the_clamp() -> None:
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.01))
    controller.set_history("r", PartHistory(h1_n_per_m=1e5, hs1_nm_per_rad=1.0))  # clamp: 1 kg / (10 ms)^2 = 1e4
    controller.grasp("r", 1.0, 0.01, (np.zeros(3), IDENTITY), (np.zeros(3), IDENTITY), False, 0.0)
    states = [controller.update(i * 0.01, (np.array([0.001 * i, 0, 0]), IDENTITY), (np.array([0.0015 * i, 0, 0]), IDENTITY),
                                np.zeros(6), False).state for i in range(1, 21)]
    assert states[-1].force.band == "above" and states[-1].force.clamp_active
    assert [s.force.stiffness for s in states] == pytest.approx([1e5] * len(states), rel=1e-12)
    assert all(s.force.stiffness_used == pytest.approx(1e4) for s in states)


def test_a_transient_window_is_not_evaluated() -> None:
    command = np.array([0.01, 0.0, 0.0])
    above = evaluate_band(command, np.array([0.0125, 0.0, 0.0]), 0.005)
    assert above.status == "above"
    # a free follower under the same coupling would have moved 12 mm too: the window is a transient
    transient = settled_evaluation(above, np.array([0.012, 0.0, 0.0]), 0.05)
    assert transient.status == "not_evaluated"
    assert transient.ratio == pytest.approx(1.25) and transient.expected_ratio == pytest.approx(1.2)
    settled = settled_evaluation(above, np.array([0.0104, 0.0, 0.0]), 0.05)
    assert settled.status == "above" and settled.expected_ratio == pytest.approx(1.04)
    wrong = evaluate_band(np.array([0.0, 0.1, 0.0]), np.zeros(3), 0.005, np.array([[1.0, 0.0, 0.0]]))
    assert settled_evaluation(wrong, np.zeros(3), 0.05).status == "wrong_direction"
