"""Default topic names (virdas_ros.ros.names) and QoS of the graph (each name can be remapped with --ros-args -r)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from virdas_ros.ros.names import (  # noqa: F401 - the names, re-exported beside their QoS
    ASSEMBLY_EVENTS,
    CLOCK,
    CONSTRAINT_REQUESTS,
    EDIT_CONSTRAINT,
    GLOVE_GRASP,
    GLOVE_JOINT_STATES,
    HAND_POSE,
    HAND_SPRING,
    HAND_WRENCH,
    JOINT_SPECS,
    LOCKSTEP_ACK,
    MARKERS,
    PART_CONTACTS,
    PART_STATES,
    SCENE_FRAME,
    STIFFNESS_STATE,
)

# Streams: reliable so that the recorder loses nothing, a deep queue for 1 kHz bursts.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
# Latched state (joint specs, scene): a late subscriber gets the last message.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Events: transient local with a deep history, so that a late subscriber (a recorder started
# after a node, a restarted viewer) still gets the events raised before it joined.
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Relays of outside drivers: best effort matches both reliable and best-effort publishers
# (mocap and glove bridges use either).
RELAY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)

# Acknowledgements: reliable, and transient local so that a player started after the nodes
# still hears them announce themselves.
LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
