"""Cloth geometry for alignment: garments, two-layer mesh, geodesics, cube map, success tests.

Pure geometry (numpy, scipy, potpourri3d): no simulator, no hardware, no clock.

Garments (single layer, faces oriented outward, vertex order = OBJ = simulator):
    Garment(vertices, faces, features, name), Feature(name, kind, loop, opening)
    Garment.load(obj_path, json_path), garment.to_files(obj_path, json_path)
    garment.edges, garment.mean_edge_length, garment.check_resolution(effector_width)
    garment.arc(feature_name, center_dir, arc_deg) -> vertex indices (grip vertices)
    make_sleeve(radius, length, cuff_radius, n_vertices, interior_depth)
"""

from robodress.cloth.feature import Feature
from robodress.cloth.garment import Garment
from robodress.cloth.sleeve import make_sleeve

__all__ = ["Feature", "Garment", "make_sleeve"]
