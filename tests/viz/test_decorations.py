"""Static scene decorations: the reference path and the lane-change cones in the viewer (issue #13)."""

from __future__ import annotations

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.maneuver import route, route_decorations
from appell.models.geometry import Decoration
from appell.models.unicycle import Unicycle
from appell.simulate import simulate
from appell.viz.animation import write_html


def test_decoration_checks():
    with pytest.raises(InvalidInputError, match="kind"):
        Decoration("x", "blob", [[0, 0, 0]])
    with pytest.raises(InvalidInputError, match="shape"):
        Decoration("x", "polyline", [[0, 0]])


def test_route_decorations_and_scene_dict():
    rt = route("iso_lane_change")
    decos = route_decorations(rt.path, rt)
    assert [d.kind for d in decos] == ["polyline", "markers"]
    assert decos[1].points.shape == (12, 3)
    assert np.allclose(decos[0].points[0, :2], rt.path.position(0.0))
    scene = Unicycle().geometry().with_decorations(*decos)
    d = scene.to_dict()["decorations"]
    assert d[1]["name"] == "cones" and len(d[1]["points"]) == 36


def test_viewer_page_carries_the_decorations(tmp_path):
    model = Unicycle()
    rt = route("iso_lane_change")
    sol = simulate(model, model.initial_state(speed=3.0), 0.5, 1e-2)
    out = write_html(sol, tmp_path / "v.html", decorations=route_decorations(rt.path, rt), fps=10)
    text = out.read_text()
    assert "S.decorations" in text and "ConeGeometry" in text
    assert '"decorations":[{"name":"reference path","kind":"polyline"' in text
    assert '{"name":"cones","kind":"markers"' in text
