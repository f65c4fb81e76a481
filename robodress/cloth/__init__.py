"""Cloth geometry for alignment: garments, two-layer mesh, geodesics, cube map, success tests.

Pure geometry (numpy, scipy, potpourri3d): no simulator, no hardware, no clock. Units
are metres; vertex order is the garment's everywhere (OBJ = MuJoCo flex = camera mesh).

Garments (one layer, faces counter-clockwise seen from outside):
    Garment(vertices (n,3), faces (m,3), features: dict[str, Feature], name)
    Feature(name, kind "boundary" | "interior", loop (k,), opening: str | None)
    Garment.load(obj_path, json_path) -> Garment;  garment.to_files(obj_path, json_path)
    garment.edges (k,2), garment.mean_edge_length [m],
    garment.check_resolution(effector_width) -> bool (logs a warning if edges > width/3)
    garment.arc(feature_name, center_dir (3,), arc_deg) -> (j,) loop vertices (grips)
    make_sleeve(radius=0.06, length=0.45, cuff_radius=None, n_vertices=500,
                interior_depth=0.09) -> Garment with armhole, cuff, armhole_target
    make_vest(width, depth, length, neck_radius, armhole_radius, n_vertices=2000,
              interior_depth=0.05): hem, collar, left/right_armhole(_target)
    make_jacket(..., sleeve_length=0.5, cuff_radius=0.055, sleeve_drop_deg=40,
                n_vertices=3000, interior_depth=0.09): collar, hem, left/right_cuff,
                left/right_armhole (seams), left/right_armhole_target (in the sleeves)

Two layers (outer = source + offset * normal, inner = source - offset * normal):
    TwoLayerMesh.from_garment(garment, offset=0.003)
    two_layer.update(vertices (n,3)) -> (2n,3)   (per tick; faces fixed: two_layer.faces)
    two_layer.source (2n,), two_layer.layer (2n,) 0 outer / 1 inner,
    two_layer.vertex(layer, source_indices) -> two-layer indices

Geodesics (one-sided, cached on the two-layer mesh):
    feature_distance(garment, two_layer, feature, layer="inner", toward=None,
                     method="fmm" | "heat" | "dijkstra" | "bfs") -> (2n,)
    mesh_distance(vertices, faces, sources, method, closed_loop) -> (n,)

Intermediate goal (cube map around the effector, faces +x -x +y -y +z -z of R_world_eff):
    render_cubemap(positions, faces, values, eye, rotation, res=32, occluders=None,
                   cull_back_faces=True) -> CubeMap(value, depth, triangle) (6,res,res)
    pick_goal(same args) -> GoalPick(direction, point, value, face, pixel, triangle) | None
    AlignmentGoal(garment, feature, layer="inner", toward=None, offset=0.003,
                  method="fmm", res=32).pick(vertices (n,3), eye, rotation, occluders)

Success tests:
    feature_crossed(loop_points (k,3), seg_start (3,), seg_end (3,)) -> bool
    limb_link(loop_points (k,3), limb (p,3): hand tip, wrist, elbow, shoulder) -> LimbLink
        (linking number, crossings, position [m] from the wrist, unclamped ratios,
        off_the_end); limb_radii(limb (p,3), capsules) -> (p-1,) [m]
    pierced(vertices (n,3), edges (e,2), capsules [(p0, p1, radius), ...], depth=0.01) -> bool
    piercing_edges(same args) -> (j,) edge indices
"""

from robodress.cloth.cubemap import CubeMap, GoalPick, pick_goal, pixel_directions, render_cubemap
from robodress.cloth.feature import Feature
from robodress.cloth.garment import Garment
from robodress.cloth.geodesic import feature_distance, mesh_distance
from robodress.cloth.goal import AlignmentGoal
from robodress.cloth.jacket import make_jacket
from robodress.cloth.limb_link import LimbLink, limb_link, limb_radii
from robodress.cloth.sleeve import make_sleeve
from robodress.cloth.success import feature_crossed, pierced, piercing_edges
from robodress.cloth.two_layer import TwoLayerMesh
from robodress.cloth.vest import make_vest

__all__ = [
    "AlignmentGoal",
    "CubeMap",
    "Feature",
    "Garment",
    "GoalPick",
    "LimbLink",
    "TwoLayerMesh",
    "feature_crossed",
    "feature_distance",
    "limb_link",
    "limb_radii",
    "make_jacket",
    "make_sleeve",
    "make_vest",
    "mesh_distance",
    "pick_goal",
    "pierced",
    "piercing_edges",
    "pixel_directions",
    "render_cubemap",
]
