# A kinematic joint between two parts, read off the DOF analysis of their strong constraints
# (paper Table 1). Geometry is in the PARENT part's frame (the scene frame when the parent is
# "world"), so that it stays valid while the parent moves.

# R4 T4
string TYPE_FIXED = fixed
# R2 T4
string TYPE_REVOLUTE = revolute
# R4 T2
string TYPE_PRISMATIC = prismatic
# R2 T2
string TYPE_CYLINDRICAL = cylindrical
# R3 T4
string TYPE_SPHERICAL = spherical
# R1 T1
string TYPE_PLANAR = planar
# R1+R2 T1
string TYPE_CYLINDER_PLANE = cylinder_plane
# R3 T1
string TYPE_SPHERE_PLANE = sphere_plane
# R0 T0
string TYPE_FREE = free
# a motion space that is none of the above
string TYPE_OTHER = other

string name                         # unique joint name, e.g. "base__slider"
string type                         # one of TYPE_*
string parent                       # parent part name ("world" for the ground)
string child                        # child part name
string rotation_class               # "R0".."R4", or "R1+R2"
string translation_class            # "T0".."T4"
uint8 dof                           # number of relative degrees of freedom, 0..6

geometry_msgs/Point axis_point      # [m] a point on the joint axis (revolute, prismatic, cylindrical, cylinder_plane)
geometry_msgs/Vector3 axis_direction # unit axis direction; zero when not applicable
geometry_msgs/Point plane_point     # [m] a point on the motion plane (planar, cylinder_plane, sphere_plane)
geometry_msgs/Vector3 plane_normal  # unit plane normal; zero when not applicable
geometry_msgs/Point center          # [m] sphere centre (spherical, sphere_plane)

# Ranges; -inf and +inf where unlimited.
float64 translation_lower_m         # [m] along axis_direction (stroke), or in-plane radius lower bound
float64 translation_upper_m         # [m]
float64 rotation_lower_rad          # [rad] about axis_direction
float64 rotation_upper_rad          # [rad]

geometry_msgs/Pose child2parent     # child part frame in the parent part frame when the joint formed ([m], unit quaternion)
string[] constraints                # names of the strong constraints that form this joint
string[] weak_constraints           # names of weak constraints on this pair (positioning only)
string[] redundant_constraints      # strong constraints that removed no further freedom
