# One request to edit the assembly relations, and what the constraint manager made of it
# (published on /assembly/constraint_requests, so that a session recording keeps it).
std_msgs/Header header              # stamp: when it was handled; frame_id: the scene frame
string source                       # node that handled it
string operation                    # EditConstraint OPERATION_*
AssemblyConstraint constraint       # as requested
float64[] rotation_range_rad        # as requested (empty: none)
float64[] translation_range_m
bool accepted
string reason
