"""Default topic names and QoS of the VIRDAS-ROS graph (each can be remapped with --ros-args -r)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SCENE_FRAME = "world"

HAND_POSE = "/hand/pose"                  # geometry_msgs/PoseStamped, tracker driver
GLOVE_JOINT_STATES = "/glove/joint_states"  # sensor_msgs/JointState [rad], glove driver
GLOVE_GRASP = "/glove/grasp"              # virdas_msgs/GraspState, glove driver
JOINT_SPECS = "/assembly/joint_specs"     # virdas_msgs/JointSpecArray, latched, constraint manager
ASSEMBLY_EVENTS = "/assembly/events"      # virdas_msgs/AssemblyEvent, every node that raises events
STIFFNESS_STATE = "/assembly/stiffness"   # virdas_msgs/StiffnessState, stiffness controller
HAND_WRENCH = "/hand/wrench"              # geometry_msgs/WrenchStamped, frame_id = held part (its COM frame)
HAND_SPRING = "/hand/spring"              # virdas_msgs/HandSpring, stiffness controller: the spring the physics evaluates
PART_STATES = "/parts/states"             # virdas_msgs/PartStateArray, physics
PART_CONTACTS = "/parts/contacts"         # virdas_msgs/ContactConstraintArray, physics
MARKERS = "/visualization/markers"        # visualization_msgs/MarkerArray, physics
CLOCK = "/clock"                          # rosgraph_msgs/Clock
# virdas_msgs/ConstraintRequest, constraint manager: each edit and its outcome
CONSTRAINT_REQUESTS = "/assembly/constraint_requests"
EDIT_CONSTRAINT = "/assembly/edit_constraint"          # virdas_msgs/srv/EditConstraint, constraint manager's service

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

LOCKSTEP_ACK = "/lockstep/ack"            # virdas_msgs/LockstepAck, nodes of a simulated-time replay
# Acknowledgements: reliable, and transient local so that a player started after the nodes
# still hears them announce themselves.
LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
