# One geometric assembly constraint between a feature of part_a and a feature of part_b.
# Features are given in their own part's frame (metres); see docs/assembly-schema.md.

# planes coincide, normals opposite
string TYPE_MATE = mate
# planes coincide, normals equal
string TYPE_ALIGN = align
# axes coincide (either direction)
string TYPE_INSERT = insert
# two points coincide
string TYPE_COINCIDENT = coincident
string TYPE_POINT_ON_PLANE = point_on_plane
string TYPE_POINT_ON_LINE = point_on_line
string TYPE_LINE_ON_PLANE = line_on_plane
# orientation only (planes or axes)
string TYPE_PARALLEL = parallel

string FEATURE_POINT = point
string FEATURE_AXIS = axis
string FEATURE_PLANE = plane

string name                         # unique constraint name in the scene
string type                         # one of TYPE_*
string part_a                       # parent part (owner of feature a)
string feature_a                    # feature name on part_a
string feature_a_kind               # one of FEATURE_*
geometry_msgs/Point feature_a_point_part       # [m], part_a frame: point, axis point or plane point
geometry_msgs/Vector3 feature_a_direction_part # unit, part_a frame: axis direction or outward plane normal (zero for a point)
string part_b                       # child part (owner of feature b)
string feature_b
string feature_b_kind
geometry_msgs/Point feature_b_point_part       # [m], part_b frame
geometry_msgs/Vector3 feature_b_direction_part # unit, part_b frame
float64 offset_m                    # [m] signed offset along the constraint normal/axis; 0 = none
bool weak                           # weak: positioning aid only, takes no part in the joint
