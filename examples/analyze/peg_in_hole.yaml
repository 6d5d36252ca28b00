# A peg r2 in the hole of a plate r1: insert (coaxial axes) plus the peg's shoulder
# mated on the plate's top face  ->  revolute about the hole axis.
# Remove the mate and the joint is cylindrical.
parts:
  plate: {position: [0.0, 0.0, 0.0]}
  peg: {position: [0.1, 0.05, 0.01], orientation: [0.0, 0.0, 0.0, 1.0]}   # frame on the shoulder, on the axis
features:
  hole:     {part: plate, axis: {point: [0.1, 0.05, 0.0], direction: [0.0, 0.0, 1.0]}}
  top:      {part: plate, plane: {point: [0.0, 0.0, 0.01], normal: [0.0, 0.0, 1.0]}}
  peg_axis: {part: peg, axis: {point: [0.0, 0.0, -0.03], direction: [0.0, 0.0, -1.0]}}
  shoulder: {part: peg, plane: {point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, -1.0]}}
constraints:
  insert_peg:  {type: insert, a: hole, b: peg_axis}
  seat:        {type: mate, a: top, b: shoulder}
