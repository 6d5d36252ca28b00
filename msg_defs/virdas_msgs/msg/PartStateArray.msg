# Every part's state at one physics step.
std_msgs/Header header              # frame_id: the scene frame; stamp: simulation time
PartState[] parts
