"""Write the hand-held test trajectory: a TUM file and a glove CSV of a human-like free-space carry of the peg, 120 Hz.

    .venv/bin/python tools/make_hand_held_fixture.py      # writes test/fixtures/hand_held_peg.{tum,glove.csv}
    .venv/bin/virdas bag import test/fixtures/hand_held_peg.tum -o test/fixtures/hand_held_peg.mcap \\
        --glove test/fixtures/hand_held_peg.glove.csv

The motion: the hand closes on the peg standing beside the block (scenes/peg_in_hole.yaml), lifts it
and carries it for 20 s along a smooth random path (band-limited: sums of sinusoids of 0.1 to
0.8 Hz, peak speed about 0.13 m/s, a wrist that turns a few degrees), sampled at 120 Hz with
0.1 mm of tracker noise and 0.5 ms of timing jitter, then sets it down where it was and opens.
Seeded, so the files are the same every run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

FIXTURES = Path(__file__).resolve().parent.parent / "test" / "fixtures"
RATE_HZ = 120.0
START_M = np.array([0.05, 0.0, 0.015])  # the peg's centre of mass in the scene
LIFT_M = 0.05                           # carried 50 mm up: clear of the block (top at 20 mm)
CARRY_S, LIFT_S, HOLD_S = 20.0, 1.0, 1.0
NOISE_M, JITTER_S = 1.0e-4, 5.0e-4


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def main() -> int:
    rng = np.random.default_rng(15)
    duration_s = HOLD_S + LIFT_S + CARRY_S + LIFT_S + HOLD_S
    times_s = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    times_s = times_s + rng.uniform(-JITTER_S, JITTER_S, times_s.size)
    times_s[0] = 0.0
    times_s = np.maximum.accumulate(times_s)
    carry_start = HOLD_S + LIFT_S
    u = np.clip((times_s - carry_start) / CARRY_S, 0.0, 1.0)
    # A smooth wander that starts and ends at rest at the lifted point: sinusoids times a window.
    window = np.sin(np.pi * u) ** 2
    path = np.zeros((times_s.size, 3))
    amplitudes = (0.075, 0.06, 0.012)
    for axis in range(3):
        for _ in range(4):
            frequency_hz = rng.uniform(0.1, 0.8)
            phase = rng.uniform(0.0, 2 * np.pi)
            path[:, axis] += amplitudes[axis] / 2 * rng.uniform(0.3, 1.0) * np.sin(
                2 * np.pi * frequency_hz * (times_s - carry_start) + phase)
    path *= window[:, None]
    path[:, 0] += 0.04 * window  # away from the block, on the peg's side
    lift = LIFT_M * (minimum_jerk((times_s - HOLD_S) / LIFT_S)
                     - minimum_jerk((times_s - carry_start - CARRY_S) / LIFT_S))
    positions_m = START_M + path + np.stack([np.zeros_like(lift), np.zeros_like(lift), lift], axis=1)
    turn_rad = np.stack([0.05 * np.sin(2 * np.pi * 0.2 * times_s), 0.04 * np.sin(2 * np.pi * 0.13 * times_s + 1.0),
                         0.08 * np.sin(2 * np.pi * 0.1 * times_s)], axis=1) * window[:, None]
    quats = Rotation.from_rotvec(turn_rad).as_quat()
    positions_m = positions_m + rng.normal(0.0, NOISE_M, positions_m.shape)
    FIXTURES.mkdir(parents=True, exist_ok=True)
    lines = ["# hand-held carry of the peg (tools/make_hand_held_fixture.py): t x y z qx qy qz qw, metres, 120 Hz"]
    lines += [f"{t:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}"
              for t, p, q in zip(times_s, positions_m, quats)]
    (FIXTURES / "hand_held_peg.tum").write_text("\n".join(lines) + "\n", encoding="utf-8")
    # The glove closes at 0.5 s (before the lift) and opens after the peg is set down.
    glove_t = np.arange(0.0, duration_s, 0.01)
    closed = (glove_t >= 0.5) & (glove_t < duration_s - 0.5)
    flexion = np.where(closed, 1.4, 0.1)
    names = [f"finger_{i}" for i in range(5)]
    rows = ["t," + ",".join(names)] + [f"{t:.3f}," + ",".join(f"{f:.3f}" for _ in names) for t, f in zip(glove_t, flexion)]
    (FIXTURES / "hand_held_peg.glove.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    speed = np.linalg.norm(np.diff(positions_m, axis=0), axis=1) / np.diff(times_s)
    print(f"{times_s.size} poses over {duration_s:.1f} s; smoothed peak speed "
          f"{np.max(np.convolve(speed, np.ones(12) / 12, mode='valid')):.3f} m/s; x {positions_m[:, 0].min():.3f} to "
          f"{positions_m[:, 0].max():.3f} m, lifted z {positions_m[240:-240, 2].min():.3f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
