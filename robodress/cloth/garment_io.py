"""Garment files: the mesh as Wavefront OBJ and its features as JSON.

The OBJ holds ``v x y z`` lines [m] in vertex order and ``f a b c`` triangles
(1-based, ``a/t/n`` forms accepted on reading). The JSON looks like::

    {"format": "robodress.garment", "version": 1, "name": "sleeve", "units": "m",
     "features": {"armhole": {"kind": "boundary", "loop": [0, 1, 2, ...]},
                  "armhole_target": {"kind": "interior", "loop": [...],
                                     "opening": "armhole"}}}

Loop indices are 0-based vertex indices of the OBJ.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from robodress.cloth.feature import FEATURE_KINDS, Feature
from robodress.cloth.validation import validate_features, validate_mesh
from robodress.errors import ConfigError

if TYPE_CHECKING:
    from robodress.cloth.garment import Garment

FORMAT = "robodress.garment"
VERSION = 1


def save_garment(garment: Garment, obj_path: str | Path, json_path: str | Path) -> None:
    """Write ``garment`` to an OBJ file and a features JSON file."""
    obj_path, json_path = Path(obj_path), Path(json_path)
    lines = [f"# {garment.name}: {garment.n_vertices} vertices, {len(garment.faces)} faces, m"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in garment.vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in garment.faces.tolist()]
    obj_path.write_text("\n".join(lines) + "\n")
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "name": garment.name,
        "units": "m",
        "mesh": obj_path.name,
        "features": {
            name: {k: v for k, v in feat.to_json().items() if k != "name"}
            for name, feat in garment.features.items()
        },
    }
    json_path.write_text(json.dumps(doc, indent=1) + "\n")


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3, 0-based) of an OBJ file.

    Raises:
        ConfigError: If the file is missing, a line does not parse, or a face is not
            a triangle.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(path, None, f"cannot read mesh: {exc.strerror}") from exc
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        parts = raw.split()
        if not parts:
            continue
        try:
            if parts[0] == "v":
                verts.append([float(p) for p in parts[1:4]])
                if len(verts[-1]) != 3:
                    raise ValueError("a vertex needs 3 coordinates")
            elif parts[0] == "f":
                idx = [int(p.split("/")[0]) for p in parts[1:]]
                if len(idx) != 3:
                    raise ValueError(f"only triangles are supported, got {len(idx)} corners")
                faces.append([i - 1 if i > 0 else len(verts) + i for i in idx])
        except ValueError as exc:
            raise ConfigError(path, f"line {lineno}", str(exc)) from exc
    return (
        np.array(verts, dtype=np.float64).reshape(-1, 3),
        np.array(faces, dtype=np.int64).reshape(-1, 3),
    )


def read_features(path: str | Path) -> tuple[str | None, dict[str, Feature]]:
    """The garment name and the features of a features JSON file.

    Raises:
        ConfigError: If the file is missing, not JSON, or a feature is malformed.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(path, None, f"cannot read features: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(path, None, f"not valid JSON: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("features"), dict):
        raise ConfigError(path, "features", "expected an object mapping names to features")
    if doc.get("format", FORMAT) != FORMAT:
        raise ConfigError(path, "format", f"expected {FORMAT!r}, got {doc.get('format')!r}")
    if doc.get("units", "m") != "m":
        raise ConfigError(path, "units", f"only metres are supported, got {doc.get('units')!r}")
    features: dict[str, Feature] = {}
    for name, entry in doc["features"].items():
        where = f"features.{name}"
        if not isinstance(entry, dict):
            raise ConfigError(path, where, "expected an object with kind and loop")
        kind = entry.get("kind")
        if kind not in FEATURE_KINDS:
            raise ConfigError(path, where + ".kind", f"unknown kind {kind!r}", FEATURE_KINDS)
        loop = entry.get("loop")
        if not isinstance(loop, list) or not all(
            isinstance(i, int) and not isinstance(i, bool) for i in loop
        ):
            raise ConfigError(path, where + ".loop", "expected a list of vertex indices")
        opening = entry.get("opening")
        if opening is not None and not isinstance(opening, str):
            raise ConfigError(path, where + ".opening", "expected a feature name")
        features[name] = Feature(name, kind, np.array(loop, dtype=np.int64), opening)
    name = doc.get("name")
    return (name if isinstance(name, str) else None), features


def load_garment(obj_path: str | Path, json_path: str | Path) -> Garment:
    """Read and validate a garment from its OBJ and features JSON.

    Raises:
        ConfigError: Naming the OBJ for mesh faults and the JSON for feature faults.
    """
    from robodress.cloth.garment import Garment

    vertices, faces = read_obj(obj_path)
    validate_mesh(vertices, faces, obj_path)
    name, features = read_features(json_path)
    validate_features(features, len(vertices), faces, json_path)
    return Garment(vertices, faces, features, name or Path(obj_path).stem)
