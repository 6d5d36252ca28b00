# One node's progress in a simulated-time (lockstep) replay. The bag player advances /clock, and
# publishes the next recorded message, only once every node that acknowledges a topic has acted
# on what was sent on it (docs/simulated-time.md).
string node                             # name of the acknowledging node
string topic                            # the input acted on: /clock, /parts/states, /hand/pose, /glove/grasp
builtin_interfaces/Time stamp           # stamp of the newest message of that topic acted on (/clock: its time); 0 announces the node
builtin_interfaces/Time part_states_stamp  # physics: stamp of the newest part states it has published (0: none yet)
