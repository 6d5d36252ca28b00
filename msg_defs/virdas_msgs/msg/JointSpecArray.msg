# Every current joint of the scene; published latched (transient local) by the constraint manager.
std_msgs/Header header              # frame_id: the scene frame; stamp: when the set last changed
JointSpec[] joints
