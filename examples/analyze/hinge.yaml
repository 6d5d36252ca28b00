# A door hinge: leaf r2 turns on the pin of leaf r1. The knuckle of r2 sits on the
# knuckle of r1 (mate of their end faces) and is coaxial with it (insert), rotation
# limited to [0, pi] rad. The leaves' faces are aligned in the closed position by a
# weak constraint (a positioning aid only). The frame r1 is turned 30 deg about z.
parts:
  r1: {position: [1.0, 0.5, 0.0], orientation: [0.0, 0.0, 0.25881905, 0.96592583]}
  r2: {position: [1.0, 0.5, 0.0], orientation: [0.0, 0.0, 0.25881905, 0.96592583]}
features:
  pin:          {part: r1, axis: {point: [0.0, 0.0, 0.0], direction: [0.0, 0.0, 1.0]}}
  knuckle_top:  {part: r1, plane: {point: [0.0, 0.0, 0.04], normal: [0.0, 0.0, 1.0]}}
  leaf1_face:   {part: r1, plane: {point: [0.05, 0.0, 0.0], normal: [0.0, 1.0, 0.0]}}
  bore:         {part: r2, axis: {point: [0.0, 0.0, 0.06], direction: [0.0, 0.0, 1.0]}}
  knuckle_foot: {part: r2, plane: {point: [0.0, 0.0, 0.04], normal: [0.0, 0.0, -1.0]}}
  leaf2_face:   {part: r2, plane: {point: [0.05, 0.0, 0.05], normal: [0.0, 1.0, 0.0]}}
constraints:
  on_pin:   {type: insert, a: pin, b: bore, limits: {rotation: [0.0, 3.141592653589793]}}
  seated:   {type: mate, a: knuckle_top, b: knuckle_foot}
  closed:   {type: align, a: leaf1_face, b: leaf2_face, weak: true}
