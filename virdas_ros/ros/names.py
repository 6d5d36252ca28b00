"""Topic names and event kinds of the VIRDAS-ROS graph: their one home, importable without rclpy
(reports, bags, the view's model). ``virdas_ros.ros.topics`` adds the QoS profiles; each name can
be remapped with ``--ros-args -r``."""

SCENE_FRAME = "world"

HAND_POSE = "/hand/pose"                  # geometry_msgs/PoseStamped, tracker driver
GLOVE_JOINT_STATES = "/glove/joint_states"  # sensor_msgs/JointState [rad], glove driver
GLOVE_GRASP = "/glove/grasp"              # virdas_msgs/GraspState, glove driver
JOINT_SPECS = "/assembly/joint_specs"     # virdas_msgs/JointSpecArray, latched, constraint manager
ASSEMBLY_EVENTS = "/assembly/events"      # virdas_msgs/AssemblyEvent, every node that raises events
STIFFNESS_STATE = "/assembly/stiffness"   # virdas_msgs/StiffnessState, stiffness controller
HAND_WRENCH = "/hand/wrench"              # virdas_msgs/HandWrench: on the held part, at its COM, scene frame
HAND_SPRING = "/hand/spring"              # virdas_msgs/HandSpring, stiffness controller: the spring the physics evaluates
PART_STATES = "/parts/states"             # virdas_msgs/PartStateArray, physics
PART_CONTACTS = "/parts/contacts"         # virdas_msgs/ContactConstraintArray, physics
MARKERS = "/visualization/markers"        # visualization_msgs/MarkerArray, physics
CLOCK = "/clock"                          # rosgraph_msgs/Clock
# virdas_msgs/ConstraintRequest, constraint manager: each edit and its outcome
CONSTRAINT_REQUESTS = "/assembly/constraint_requests"
EDIT_CONSTRAINT = "/assembly/edit_constraint"          # virdas_msgs/srv/EditConstraint, constraint manager's service
LOCKSTEP_ACK = "/lockstep/ack"            # virdas_msgs/LockstepAck, nodes of a simulated-time replay

# virdas_msgs/AssemblyEvent KIND_* values, by number (test/ros/test_names.py checks them against the message).
EVENT_KIND_NAMES = {
    0: "captured", 1: "joint_formed", 2: "joint_changed", 3: "joint_removed", 4: "released",
    5: "redundant", 6: "conflict", 7: "hard_to_assemble", 8: "grasped", 9: "ungrasped",
    10: "rollback", 11: "rejected_input", 12: "wrong_direction", 13: "experience_updated",
    14: "behind_real_time", 15: "interference",
}
EVENT_KIND_NUMBERS = {name: number for number, name in EVENT_KIND_NAMES.items()}
"""The inverse of EVENT_KIND_NAMES: an event kind's name (as the core and the reports spell it) to its number."""
