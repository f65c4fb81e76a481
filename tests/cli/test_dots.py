"""``robodress dots``: a task's dot layout as a table and a plot a person can follow."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from PIL import Image

from robodress.cli import main
from robodress.tools.dots import task_layout, view_axes


def test_dots_writes_the_layout_of_the_tasks_template(tmp_path, capsys):
    out = tmp_path / "dots"
    assert main(["dots", "sleeve", "--out", str(out)]) == 0
    assert "dots" in capsys.readouterr().out
    garment, layout, _ = task_layout("sleeve")
    with (out / "dots.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == layout.n_markers
    for row, v, c in zip(rows, layout.vertex_ids, layout.colours, strict=True):
        assert int(row["vertex"]) == v
        assert row["rgb"] == "#" + "".join(f"{int(x):02x}" for x in layout.palette[c])
        rest = garment.vertices[v]
        assert np.allclose([float(row[k]) for k in ("x_m", "y_m", "z_m")], rest, atol=1e-4)
    picture = np.asarray(Image.open(out / "dots.png").convert("RGB"))
    assert picture.shape[0] > 300 and picture.shape[1] > 300
    red = np.all(np.abs(picture.astype(int) - layout.palette[0]) < 40, axis=2)
    assert red.sum() > 50  # the red dots are drawn in their colour


def test_dots_of_an_unknown_task_is_a_clear_error(capsys):
    assert main(["dots", "kitchen"]) == 2
    assert "kitchen" in capsys.readouterr().err


def test_the_plot_reads_along_as_the_table_does(tmp_path):
    garment, layout, _ = task_layout("sleeve")
    along, across, depth = view_axes(garment.vertices)
    assert along == 2 and {across, depth} == {0, 1}  # z: the table's z_m
    z = garment.vertices[:, along]
    assert z.max() == pytest.approx(0.0, abs=1e-9) and z.min() == pytest.approx(-0.45, abs=1e-3)
    armhole = garment.vertices[garment.features["armhole"].loop]
    assert np.allclose(armhole[:, along], 0.0)  # the armhole end, marked on the plot, at z = 0
