# One contact record between two parts (paper section 1.2). For vertex/face contacts the
# vertex's owner is the master. Vectors are in the frame of the enclosing array's header.

uint8 TYPE_VERTEX_FACE = 0
uint8 TYPE_EDGE_EDGE = 1

uint8 FRICTION_NONE = 0             # frictionless
uint8 FRICTION_INFINITE = 1         # no sliding
uint8 FRICTION_COULOMB = 2          # Coulomb friction with friction_coefficient

uint32 id                           # stable while the contact persists
string master                       # part owning the vertex (vertex/face) or edge e_m (edge/edge)
string slave                        # part owning the face (vertex/face) or edge e_s
uint8 type                          # TYPE_*
geometry_msgs/Point position        # [m] the vertex, or the crossing point of the two edges
geometry_msgs/Vector3 edge_master   # unit e_m (edge/edge; zero for vertex/face)
geometry_msgs/Vector3 edge_slave    # unit e_s (edge/edge; zero for vertex/face)
geometry_msgs/Vector3 normal        # unit: the face's outward normal (vertex/face) or e_m x e_s normalised (edge/edge)
float64 restitution                 # [1] in [0, 1], set by the designer
uint8 friction_model                # FRICTION_*
float64 friction_coefficient        # [1] Coulomb coefficient (FRICTION_COULOMB only)
float64 penetration_m               # [m] signed distance, negative when penetrating
float64 normal_force_n              # [N] magnitude of the normal contact force at the last step
