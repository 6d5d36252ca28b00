# The hand-part coupling spring, published by the stiffness controller with every hand pose and
# evaluated by the physics at every step against its own newest state (docs/stiffness.md).
# Everything is in the scene frame (header.frame_id) at the held part's centre of mass.
std_msgs/Header header                        # stamp: the hand pose's stamp; frame_id: the scene frame
string part                                   # held part; "" = nothing held: zero wrench on every part
geometry_msgs/Point target_position           # [m, scene frame] the part's COM target x0 + P0
geometry_msgs/Quaternion target_orientation   # [1, part to scene] the grasp orientation turned by the hand
float64 force_stiffness_n_per_m               # Cf [N/m], after the stability clamp
float64 torque_stiffness_nm_per_rad           # Cs [N m/rad], after the stability clamp
float64 force_damping_n_s_per_m               # D [N s/m] on (hand velocity - part velocity)
float64 torque_damping_nm_s_per_rad           # Ds [N m s/rad] on (hand angular velocity - part angular velocity)
geometry_msgs/Vector3 hand_linear_velocity    # [m/s, scene frame] hand velocity (finite difference of hand poses)
geometry_msgs/Vector3 hand_angular_velocity   # [rad/s, scene frame] hand angular velocity
geometry_msgs/Vector3 carried_force           # [N, scene frame] feed-forward force on the COM (the carried weight; 0 when off)
bool geometric                                # geometric mode: the physics moves the part to the target, no dynamics
builtin_interfaces/Time part_state_stamp      # stamp of the part state the controller computed against
geometry_msgs/Point part_com                  # [m, scene frame] the part's COM in that state
geometry_msgs/Quaternion part_orientation     # [1, part to scene] the part's orientation in that state
