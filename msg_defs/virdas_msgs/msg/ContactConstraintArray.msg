# The current contact records; a record absent from the next array has been removed (parts separated).
std_msgs/Header header              # frame_id: the scene frame
ContactConstraint[] contacts
