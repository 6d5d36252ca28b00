"""Physics: scene loading with meshes, the PyBullet engine behind a small interface, joint designs."""
