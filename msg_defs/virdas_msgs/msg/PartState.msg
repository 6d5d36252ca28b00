# The state of one part. Pose and twist are of the part's centre-of-mass frame in the scene frame.
string name
geometry_msgs/Pose pose             # [m], unit quaternion; part frame in the scene frame
geometry_msgs/Twist twist           # linear [m/s], angular [rad/s], both in the scene frame
bool fixed                          # part is fixed to the ground
bool constrained                    # part is held by a joint or is in contact (constrained space)
bool grasped                        # part is held by the hand
