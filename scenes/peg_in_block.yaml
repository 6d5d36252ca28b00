# Scene imported from peg_in_block.step by `virdas scene from-step` (--density 7850 --units mm --relations all).
# Features come from the B-rep faces; constraints are suggestions: keep, delete or mark them weak.
# Per part: faces, mass source, collision shape and why:
#   block (MANIFOLD_SOLID_BREP 'block'): 1 cylinder, 7 plane; density from --density; collision brep_pieces: concave solid (volume 0.988 of its hull): 17 convex pieces cut along its faces' planes and 16 half-planes per hole; hull overfill 0.03%, hole sag 0.100 mm
#   peg (MANIFOLD_SOLID_BREP 'peg'): 1 cylinder, 2 plane; density from STEP material; collision cylinder: a cylinder along part z with two end faces
format: virdas-scene/1
name: peg_in_block
description: 'Imported from peg_in_block.step: block, peg.'
units: mm
gravity_m_s2: [0.0, 0.0, -9.81]
timestep_s: 0.001
ground: {enabled: true, height_m: 0.0}
defaults: {friction: 0.3, restitution: 0.0, friction_model: coulomb, max_assembly_force_n: 20.0}
parts:
- name: block
  mesh: meshes/peg_in_block/block.obj
  fixed: true
  mass_kg: 0.55853152977
  com: [0.0, 0.0, 9.940303547]
  inertia_kg_m2: [0.00018813064838, 0.00018813064838, 0.000339029842282, 0.0, 0.0, 0.0]
  pose:
    position: [0.0, 0.0, 0.0]
    orientation: [0.0, 0.0, 0.0, 1.0]
  collision:
    shape: compound
    meshes: [meshes/peg_in_block/block_piece01.obj, meshes/peg_in_block/block_piece02.obj, meshes/peg_in_block/block_piece03.obj,
      meshes/peg_in_block/block_piece04.obj, meshes/peg_in_block/block_piece05.obj, meshes/peg_in_block/block_piece06.obj,
      meshes/peg_in_block/block_piece07.obj, meshes/peg_in_block/block_piece08.obj, meshes/peg_in_block/block_piece09.obj,
      meshes/peg_in_block/block_piece10.obj, meshes/peg_in_block/block_piece11.obj, meshes/peg_in_block/block_piece12.obj,
      meshes/peg_in_block/block_piece13.obj, meshes/peg_in_block/block_piece14.obj, meshes/peg_in_block/block_piece15.obj,
      meshes/peg_in_block/block_piece16.obj, meshes/peg_in_block/block_piece17.obj]
  color_rgba: [0.55, 0.6, 0.7, 1.0]
- name: peg
  mesh: meshes/peg_in_block/peg.obj
  mass_kg: 0.018496126748
  com: [0.0, 0.0, 0.0]
  inertia_kg_m2: [1.50281029828e-06, 1.50281029828e-06, 2.3120158435e-07, 0.0, 0.0, 0.0]
  pose:
    position: [0.05, 0.0, 0.015]
    orientation: [0.0, 0.0, 0.0, 1.0]
  collision:
    shape: cylinder
    radius: 5.0
    height: 30.0
    center: [0.0, 0.0, 0.0]
  color_rgba: [0.85, 0.55, 0.2, 1.0]
features:
  block_plane1:
    part: block
    plane:
      point: [-0.03, -1.42108547152e-18, 0.01]
      normal: [-1.0, 0.0, 0.0]
    capture_radius: 0.0316227766017
  block_plane2:
    part: block
    plane:
      point: [-1.7763568394e-18, -0.03, 0.01]
      normal: [0.0, -1.0, 0.0]
    capture_radius: 0.0316227766017
  block_plane3:
    part: block
    plane:
      point: [6.66133814775e-19, -5.34333279412e-20, 0.02]
      normal: [0.0, 0.0, 1.0]
    capture_radius: 0.0424264068712
  block_plane4:
    part: block
    plane:
      point: [-1.7763568394e-18, 0.03, 0.01]
      normal: [0.0, 1.0, 0.0]
    capture_radius: 0.0316227766017
  block_plane5:
    part: block
    plane:
      point: [-6.52256026967e-19, 2.36847578587e-19, 0.0]
      normal: [0.0, 0.0, -1.0]
    capture_radius: 0.0424264068712
  block_plane6:
    part: block
    plane:
      point: [0.03, -1.42108547152e-18, 0.01]
      normal: [1.0, 0.0, 0.0]
    capture_radius: 0.0316227766017
  block_plane7:
    part: block
    plane:
      point: [-8.881784197e-19, -3.682917801e-19, 0.01]
      normal: [0.0, 0.0, 1.0]
    capture_radius: 0.0052
  block_hole1:
    part: block
    axis:
      point: [0.0, 0.0, 0.015]
      direction: [0.0, 0.0, 1.0]
    capture_radius: 0.025
    radius: 0.0052
    role: hole
  peg_plane1:
    part: peg
    plane:
      point: [8.881784197e-19, -4.95230271968e-19, 0.015]
      normal: [0.0, 0.0, 1.0]
    capture_radius: 0.005
  peg_plane2:
    part: peg
    plane:
      point: [8.881784197e-19, -4.95230271968e-19, -0.015]
      normal: [0.0, 0.0, -1.0]
    capture_radius: 0.005
  peg_pin1:
    part: peg
    axis:
      point: [0.0, 0.0, 0.0]
      direction: [0.0, 0.0, 1.0]
    radius: 0.005
    role: pin
constraints:
  insert__block_hole1__peg_pin1: {type: insert, a: block_hole1, b: peg_pin1}
  mate__block_plane7__peg_plane2: {type: mate, a: block_plane7, b: peg_plane2}
