# The variable-stiffness spring coupling the hand to the held part (paper section 2).
uint8 BAND_NOT_EVALUATED = 0        # hand barely moved, or nothing held
uint8 BAND_BELOW = 1                # beta/alpha < 0.8: stiffness too low, being raised
uint8 BAND_IN = 2                   # 0.8 <= beta/alpha <= 1.1
uint8 BAND_ABOVE = 3                # beta/alpha > 1.1: stiffness too high, being lowered
uint8 BAND_WRONG_DIRECTION = 4      # the part is blocked along the commanded direction

std_msgs/Header header              # frame_id: the scene frame
string part                         # held part; empty when nothing is held
bool grasped
bool constrained                    # constrained space (held by joints or contacts) vs free space
int16 mass_class                    # experience-table mass class used: floor(4 log10(m / 1 kg)), negative below 1 kg
float64 force_stiffness_n_per_m     # Cf [N/m]
float64 torque_stiffness_nm_per_rad # Cs [N m/rad]
float64 force_damping_n_s_per_m     # [N s/m]
float64 torque_damping_nm_s_per_rad # [N m s/rad]
bool clamp_active                   # stiffness or damping limited by the stability clamp
float64 displacement_ratio          # [1] beta/alpha, translation; NaN when not evaluated
float64 rotation_ratio              # [1] beta/alpha, rotation; NaN when not evaluated
uint8 band                          # BAND_*, translation
uint8 rotation_band                 # BAND_*, rotation
float64 commanded_displacement_m    # [m] |P0|, hand displacement since the grasp
float64 force_n                     # [N] magnitude of the commanded force
float64 torque_nm                   # [N m] magnitude of the commanded torque
bool hard_to_assemble               # force above the part's maximum assembly force
