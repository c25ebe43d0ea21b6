"""Stateless helpers the operators share: image planes, cameras, points <-> properties, the
head's mesh data, shape keys and materials. They take Blender data and plain values, return
results, and keep no state of their own (the state lives in ``scene.facesynth``)."""
