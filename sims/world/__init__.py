"""The PyBullet world: configuration, plain data types, procedural scenes and their meshes and
textures, the robot with its actuation noise, the sensors and `PointNavEnv`. Imports nothing
else of sims; pybullet loads only when an environment or a scene is built."""
