"""Reads a mesh file (PLY or OBJ) with meshio, an independent reader, and
prints what it found as JSON: vertex and triangle counts, coordinate sums,
whether every edge has exactly two triangles, and the enclosed volume.
usage: read_mesh.py FILE
"""
import json
import sys

import meshio
import numpy as np

mesh = meshio.read(sys.argv[1])
points = np.asarray(mesh.points, dtype=np.float64)
tris = np.concatenate([c.data for c in mesh.cells if c.type == "triangle"]) if mesh.cells else np.zeros((0, 3), int)
edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
_, counts = np.unique(edges, axis=0, return_counts=True)
a, b, c = (points[tris[:, k]] for k in range(3))
volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
print(json.dumps({
    "vertices": int(points.shape[0]),
    "triangles": int(tris.shape[0]),
    "coordinate_sum": float(points.sum()),
    "max_index": int(tris.max()) if len(tris) else -1,
    "closed": bool(len(counts) > 0 and np.all(counts == 2)),
    "volume": volume,
    "point_data": sorted(mesh.point_data.keys()),
}))
