"""Live pose correctives in Blender: evaluator (handlers), sink (where offsets are written), bake."""
