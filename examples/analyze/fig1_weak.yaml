# The paper's Fig. 1: block r2 in the slot of r1.
# Mate a-a' (floor), mate b-b' (slot wall), align c-c' (end faces) marked weak.
# Weak constraints take no part in the joint: r1 -> r2 is prismatic along the slot.
parts:
  r1: {position: [0.0, 0.0, 0.0], orientation: [0.0, 0.0, 0.0, 1.0]}
  r2: {position: [0.05, 0.025, 0.02], orientation: [0.0, 0.0, 0.0, 1.0]}   # block 0.1 x 0.05 x 0.04 m, frame at its centre
features:
  a:  {part: r1, plane: {point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0]}}     # slot floor
  b:  {part: r1, plane: {point: [0.0, 0.0, 0.0], normal: [0.0, 1.0, 0.0]}}     # slot wall
  c:  {part: r1, plane: {point: [0.0, 0.0, 0.0], normal: [-1.0, 0.0, 0.0]}}    # end face of r1
  a': {part: r2, plane: {point: [0.0, 0.0, -0.02], normal: [0.0, 0.0, -1.0]}}  # block bottom
  b': {part: r2, plane: {point: [0.0, -0.025, 0.0], normal: [0.0, -1.0, 0.0]}} # block side
  c': {part: r2, plane: {point: [-0.05, 0.0, 0.0], normal: [-1.0, 0.0, 0.0]}}  # block end
constraints:
  aa: {type: mate, a: a, b: "a'"}
  bb: {type: mate, a: b, b: "b'"}
  cc: {type: align, a: c, b: "c'", weak: true}   # positioning aid only
