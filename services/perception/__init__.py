"""Perception: segments -> per-object world-frame point clouds with normals."""
