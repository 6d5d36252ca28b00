# The state of one part, in the scene frame.
string name
geometry_msgs/Pose pose             # [m], unit quaternion: the part frame (its mesh and features' frame) in the scene frame
geometry_msgs/Twist twist           # linear [m/s]: velocity of the centre of mass; angular [rad/s]; both in the scene frame
geometry_msgs/Point com             # [m] centre of mass in the scene frame
bool fixed                          # part is fixed to the ground
bool constrained                    # part is held by a joint or is in contact (constrained space)
bool grasped                        # part is held by the hand
