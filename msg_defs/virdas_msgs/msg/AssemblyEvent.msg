# Something that happened in the assembly: capture, joint change, conflict, difficulty, fault.
uint8 KIND_CAPTURED = 0             # a relation's features came within capture tolerance
uint8 KIND_JOINT_FORMED = 1
uint8 KIND_JOINT_CHANGED = 2
uint8 KIND_JOINT_REMOVED = 3
uint8 KIND_RELEASED = 4             # a relation was pulled free
uint8 KIND_REDUNDANT = 5            # a constraint removed no further freedom
uint8 KIND_CONFLICT = 6             # constraints that cannot hold together
uint8 KIND_HARD_TO_ASSEMBLE = 7     # assembly force above the designer's maximum
uint8 KIND_GRASPED = 8
uint8 KIND_UNGRASPED = 9
uint8 KIND_ROLLBACK = 10            # physics state was non-finite or exploding and was rolled back
uint8 KIND_REJECTED_INPUT = 11      # a malformed input was rejected (message says which)
uint8 KIND_WRONG_DIRECTION = 12     # force applied the wrong way (part blocked along the command)
uint8 KIND_EXPERIENCE_UPDATED = 13  # a settled stiffness updated the experience table (value: stiffness)
uint8 KIND_BEHIND_REAL_TIME = 14     # the physics cannot keep real time (value: the real-time factor it reaches)
uint8 KIND_INTERFERENCE = 15        # geometric mode: the hand asked for a pose inside another part, stopped at contact (value: depth [m])

std_msgs/Header header              # frame_id: the scene frame
uint8 kind                          # KIND_*
string source                       # node name that raised the event
string[] parts                      # parts involved
string[] constraints                # constraints involved
string joint_type                   # JointSpec TYPE_* where relevant
float64 value                       # kind-specific magnitude, e.g. force [N]; NaN when unused
geometry_msgs/Pose pose             # pose of the (first) part involved, scene frame
string message                      # human-readable explanation
