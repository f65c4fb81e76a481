import json
import logging

import numpy as np
import pytest

from robodress.cloth import Feature, Garment, make_sleeve
from robodress.cloth.mesh_ops import boundary_loops, face_normals
from robodress.errors import ConfigError, UnknownNameError


@pytest.fixture(scope="module")
def sleeve() -> Garment:
    return make_sleeve(n_vertices=500)


def test_sleeve_shape_and_features(sleeve):
    v = sleeve.vertices
    assert 450 <= sleeve.n_vertices <= 560
    arm = v[sleeve.features["armhole"].loop]
    cuff = v[sleeve.features["cuff"].loop]
    target = v[sleeve.features["armhole_target"].loop]
    np.testing.assert_allclose(arm[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(arm[:, :2], axis=1), 0.06, rtol=1e-12)
    np.testing.assert_allclose(cuff[:, 2], -0.45, atol=1e-12)
    np.testing.assert_allclose(target[:, 2], -0.09, atol=1e-12)
    np.testing.assert_allclose(arm.mean(axis=0), 0.0, atol=1e-12)
    assert sleeve.features["armhole_target"].opening == "armhole"
    assert sleeve.features["armhole"].kind == "boundary"
    assert len(boundary_loops(sleeve.faces, sleeve.n_vertices)) == 2


def test_sleeve_faces_point_outward_and_are_near_equilateral(sleeve):
    fn = face_normals(sleeve.vertices, sleeve.faces)
    radial = sleeve.vertices[sleeve.faces].mean(axis=1)
    radial[:, 2] = 0.0
    assert (np.einsum("ij,ij->i", fn, radial) > 0).all()
    e = sleeve.vertices[sleeve.edges]
    lengths = np.linalg.norm(e[:, 0] - e[:, 1], axis=1)
    assert lengths.max() / lengths.min() < 1.15
    assert sleeve.mean_edge_length == pytest.approx(lengths.mean())


def test_cuff_radius_and_resolution_range():
    g = make_sleeve(radius=0.07, cuff_radius=0.04, length=0.5, n_vertices=6000)
    assert 5500 <= g.n_vertices <= 6500
    cuff = g.vertices[g.features["cuff"].loop]
    np.testing.assert_allclose(np.linalg.norm(cuff[:, :2], axis=1), 0.04, rtol=1e-12)
    small = make_sleeve(n_vertices=300)
    assert 250 <= small.n_vertices <= 350
    assert small.mean_edge_length > g.mean_edge_length


def test_check_resolution_warns(caplog):
    coarse = make_sleeve(n_vertices=300)
    with caplog.at_level(logging.WARNING):
        assert coarse.check_resolution(0.07) is False
    assert "mean edge" in caplog.text
    caplog.clear()
    fine = make_sleeve(n_vertices=1000)
    with caplog.at_level(logging.WARNING):
        assert fine.check_resolution(0.07) is True
    assert caplog.text == ""


def test_arc_selects_contiguous_vertices_around_direction(sleeve):
    loop = sleeve.features["armhole"].loop
    arc = sleeve.arc("armhole", [0.0, 1.0, 0.0], 120.0)
    pts = sleeve.vertices[arc]
    angles = np.degrees(np.arctan2(pts[:, 0], pts[:, 1]))  # angle from +y
    assert np.abs(angles).max() <= 60.0 + 1e-9
    expected = np.count_nonzero(
        np.abs(np.degrees(np.arctan2(*sleeve.vertices[loop][:, :2].T))) <= 60.0
    )
    assert len(arc) == expected
    pos = np.searchsorted(loop, arc)
    assert set(np.diff(pos) % len(loop)) == {1}
    assert len(sleeve.arc("armhole", [1, 0, 0], 360.0)) == len(loop)
    with pytest.raises(ConfigError, match="normal"):
        sleeve.arc("armhole", [0, 0, 1], 90.0)
    with pytest.raises(UnknownNameError, match="armhole_target"):
        sleeve.arc("collar", [1, 0, 0], 90.0)


def _square_grid(n=4):
    # n x n vertices, 2 (n-1)^2 triangles, oriented +z
    xs, ys = np.meshgrid(np.arange(float(n)), np.arange(float(n)))
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], axis=1)
    f = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = n * j + i
            f += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    return v, np.array(f)


RIM = [0, 1, 2, 3, 7, 11, 15, 14, 13, 12, 8, 4]
RING = [5, 6, 10, 9]


def test_validation_errors_name_the_fault():
    v, f = _square_grid()
    rim = Feature("rim", "boundary", RIM)
    ring = Feature("ring", "interior", RING, "rim")
    Garment(v, f, {"rim": rim, "ring": ring})  # valid
    bad_v = v.copy()
    bad_v[4, 1] = np.nan
    with pytest.raises(ConfigError, match=r"vertices\[4\].*not finite"):
        Garment(bad_v, f, {"rim": rim})
    with pytest.raises(ConfigError, match="out of range"):
        Garment(v, np.vstack([f, [0, 1, 16]]), {})
    with pytest.raises(ConfigError, match="non-manifold edge"):
        Garment(v, np.vstack([f, [0, 5, 1]]), {})
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(ConfigError, match="orientation"):
        Garment(v, flipped, {})
    with pytest.raises(ConfigError, match="used by no face"):
        Garment(np.vstack([v, [9.0, 9.0, 9.0]]), f, {})
    broken = RIM[:5] + RIM[6:]
    with pytest.raises(ConfigError, match=r"features\.rim.*not a closed loop.*\(7, 15\)"):
        Garment(v, f, {"rim": Feature("rim", "boundary", broken)})
    with pytest.raises(ConfigError, match=r"features\.rim.*out of range"):
        Garment(v, f, {"rim": Feature("rim", "boundary", [0, 1, 17])})
    with pytest.raises(ConfigError, match=r"features\.ring: is a boundary feature.*interior"):
        Garment(v, f, {"ring": Feature("ring", "boundary", RING)})
    with pytest.raises(ConfigError, match=r"features\.ring\.opening.*unknown feature 'cuff'"):
        Garment(v, f, {"ring": Feature("ring", "interior", RING, "cuff")})
    with pytest.raises(ConfigError, match="on the boundary"):
        Garment(v, f, {"ring": Feature("ring", "interior", RIM)})
    with pytest.raises(ConfigError, match="twice"):
        Garment(v, f, {"ring": Feature("ring", "interior", [5, 6, 10, 6])})


def test_obj_json_round_trip(tmp_path, sleeve):
    obj, js = tmp_path / "s.obj", tmp_path / "s.json"
    sleeve.to_files(obj, js)
    back = Garment.load(obj, js)
    np.testing.assert_allclose(back.vertices, sleeve.vertices, atol=1e-9)
    np.testing.assert_array_equal(back.faces, sleeve.faces)
    assert back.features == sleeve.features
    assert back.name == "sleeve"
    assert obj.read_text().splitlines()[1].startswith("v ")


def test_load_errors_name_file_and_feature(tmp_path, sleeve):
    obj, js = tmp_path / "s.obj", tmp_path / "s.json"
    sleeve.to_files(obj, js)
    doc = json.loads(js.read_text())
    doc["features"]["cuff"]["loop"] = doc["features"]["cuff"]["loop"][::2]
    js.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"s\.json: features\.cuff\.loop.*closed loop") as err:
        Garment.load(obj, js)
    assert err.value.path == js
    doc["features"]["cuff"]["kind"] = "seam"
    js.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"features\.cuff\.kind.*valid: boundary, interior"):
        Garment.load(obj, js)
    lines = obj.read_text().splitlines()
    lines[5] = "v 0 nan 0"
    obj.write_text("\n".join(lines))
    with pytest.raises(ConfigError, match=r"s\.obj: vertices\[4\]"):
        Garment.load(obj, js)
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n")
    with pytest.raises(ConfigError, match=r"s\.obj: line 5.*triangles"):
        Garment.load(obj, js)
    with pytest.raises(ConfigError, match="cannot read"):
        Garment.load(tmp_path / "missing.obj", js)
