# The hand's wrench on the held part (/hand/wrench): applied at the part's centre of mass, its force
# and torque in the scene frame. Published for every hand pose the stiffness controller acts on.
std_msgs/Header header              # frame_id: the scene frame; stamp: that of the hand pose it answers
string part                         # the held part; empty when nothing is held (then a zero wrench)
geometry_msgs/Wrench wrench         # force [N] and torque [N m] about the part's centre of mass, scene-frame axes
