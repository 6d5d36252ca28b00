"""Variable-stiffness spring from hand displacement to assembly wrench (docs/stiffness.md), as a package:

- ``law``: the spring's force and torque, the stability clamp of stiffness and damping;
- ``selection``: the stiffness chosen at a grasp (the part's history, the other space's, the table);
- ``band``: the tuning band, beta / alpha over a settled window, and the free motion it is measured in;
- ``follower``: a free part driven by the same coupling, which tells a settled window from a transient
  (``follower_kernel``: its integration over an update interval, compiled);
- ``records``: the configuration, the events and what an update returns;
- ``controller``: :class:`StiffnessController`, which grasps, updates (spring, tuning) and releases.

Every public name is importable from ``virdas_ros.core.stiffness``.
"""

from virdas_ros.core.stiffness.law import (
    BandStatus, SelectionSource, SpringKind, STIFFNESS_SAFETY_FACTOR, DAMPING_SAFETY_FACTOR,
    DELAY_STIFFNESS_FACTOR, DELAY_DAMPING_FACTOR, as_positive, smallest_principal_inertia_kg_m2,
    rotation_displacement_rotvec, spring_force_n, torsion_torque_nm, CouplingGains, stiffness_limit,
    clamp_coupling,
)
from virdas_ros.core.stiffness.selection import (
    PartHistory, Selection, select_stiffness,
)
from virdas_ros.core.stiffness.band import (
    BandEvaluation, settled_evaluation, evaluate_band, FreeMotion,
)
from virdas_ros.core.stiffness.records import (
    StiffnessConfig, HardToAssemble, WrongDirection, ExperienceUpdated, StiffnessEvent, SpringState, StiffnessState,
    SpringCommand,
    WrenchCommand,
)
from virdas_ros.core.stiffness.controller import (
    StiffnessController,
)


__all__ = [
    "BandStatus", "SelectionSource", "SpringKind", "STIFFNESS_SAFETY_FACTOR", "DAMPING_SAFETY_FACTOR",
    "DELAY_STIFFNESS_FACTOR", "DELAY_DAMPING_FACTOR", "as_positive", "smallest_principal_inertia_kg_m2",
    "rotation_displacement_rotvec", "spring_force_n", "torsion_torque_nm", "CouplingGains", "stiffness_limit",
    "clamp_coupling", "PartHistory", "Selection", "select_stiffness", "BandEvaluation", "settled_evaluation",
    "evaluate_band", "FreeMotion", "StiffnessConfig", "HardToAssemble", "WrongDirection", "ExperienceUpdated",
    "StiffnessEvent", "SpringState", "StiffnessState", "SpringCommand", "WrenchCommand", "StiffnessController",
]
