"""Topic names and event kinds as plain strings, for code that must not import rclpy (reports, bags)."""

SCENE_FRAME = "world"
HAND_POSE = "/hand/pose"
GLOVE_JOINT_STATES = "/glove/joint_states"
GLOVE_GRASP = "/glove/grasp"
JOINT_SPECS = "/assembly/joint_specs"
ASSEMBLY_EVENTS = "/assembly/events"
STIFFNESS_STATE = "/assembly/stiffness"
HAND_WRENCH = "/hand/wrench"
PART_STATES = "/parts/states"
PART_CONTACTS = "/parts/contacts"
MARKERS = "/visualization/markers"
CLOCK = "/clock"

# virdas_msgs/AssemblyEvent KIND_* values, by number.
EVENT_KIND_NAMES = {
    0: "captured", 1: "joint_formed", 2: "joint_changed", 3: "joint_removed", 4: "released",
    5: "redundant", 6: "conflict", 7: "hard_to_assemble", 8: "grasped", 9: "ungrasped",
    10: "rollback", 11: "rejected_input", 12: "wrong_direction", 13: "experience_updated",
    14: "behind_real_time", 15: "interference",
}
