# Grasp state derived from the glove's finger flexion, with hysteresis.
std_msgs/Header header
bool grasping                       # true between a grasp onset and a release
float64 flexion_rad                 # [rad] mean finger flexion used for the decision
float64 close_threshold_rad         # [rad] flexion above which a grasp starts
float64 open_threshold_rad          # [rad] flexion below which a grasp ends
