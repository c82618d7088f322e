"""Figs. 3–7 as in a paper: one style, math text, units on every axis, labels that hide no curve."""

from __future__ import annotations

import re

import numpy as np
import pytest

from appell.analysis import root_locus
from appell.models.unicycle import Unicycle
from appell.papers.cao2024.figures import flywheel_figure, locus_title, root_locus_figure, simulation_figure
from appell.viz.figures import STYLE, pyplot


@pytest.fixture(scope="module")
def locus30():
    return root_locus(Unicycle(), 30.0, 30.0, v_max=10.0, n=201)


def _texts(fig):
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text")) if t.get_text()]


def _outside_math(text: str) -> str:
    return re.sub(r"\$[^$]*\$", "", text)


def test_root_locus_title_and_labels_are_math_text_with_units(locus30):
    fig = root_locus_figure(locus30, figure_number=4)
    assert fig._suptitle.get_text() == locus_title(30.0, 30.0, 4)
    assert "$\\omega_b^* = \\omega_s^* = 30$ rad/s" in fig._suptitle.get_text()
    for text in _texts(fig):  # no literal underscore or asterisk outside math text
        assert "_" not in _outside_math(text) and "*" not in _outside_math(text), text
    for ax in fig.axes:
        assert re.search(r"\[.+\]$", ax.get_xlabel()) and re.search(r"\[.+\]$", ax.get_ylabel()), ax.get_title()
    assert [ax.get_ylabel() for ax in fig.axes] == ["Im $\\lambda$ [1/s]", "Re $\\lambda$ [1/s]", "Im $\\lambda$ [1/s]"]
    pyplot().close(fig)


def test_root_locus_labels_hide_no_curve(locus30):
    fig = root_locus_figure(locus30)
    fig.canvas.draw()
    # no legend or free text inside the panels; the one legend (with v*_cr) lies below them all
    for ax in fig.axes:
        assert ax.get_legend() is None and not [t for t in ax.texts if t.get_text()]
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert any("v^*_{cr}" in t and "1.34 m/s" in t for t in labels), labels
    box = legend.get_window_extent()
    assert all(not box.overlaps(ax.get_window_extent()) for ax in fig.axes)
    pyplot().close(fig)


def test_root_locus_arrows_point_towards_increasing_speed(locus30):
    fig = root_locus_figure(locus30)
    ax = fig.axes[0]
    arrows = [c for c in ax.get_children() if getattr(c, "arrow_patch", None)]
    assert len(arrows) >= 6  # two per moving branch
    speeds = locus30.speeds
    branches = [*locus30.pitch.T, *locus30.tilt.T]
    for a in arrows:
        head, tail = np.array(a.xy), np.array(a.xyann)
        # the arrow joins two points of one branch, the head at the higher speed
        for z in branches:
            pts = np.column_stack([z.real, z.imag])
            ih = np.flatnonzero(np.all(np.isclose(pts, head), axis=1))
            it = np.flatnonzero(np.all(np.isclose(pts, tail), axis=1))
            if ih.size and it.size:
                assert speeds[ih.max()] > speeds[it.min()]
                break
        else:
            raise AssertionError(f"arrow {tail} -> {head} is not on a branch")
    pyplot().close(fig)


def test_every_panel_of_figs_6_and_7_has_a_y_label_with_a_unit():
    from appell.scenario import load_scenario

    sc = load_scenario("table3-set2")
    sol = sc.model_copy(update={"solver": sc.solver.model_copy(update={"t_final": 0.5})}).run()
    for fig in (simulation_figure([sol], ["set 2"]), flywheel_figure([sol], ["set 2"])):
        for ax in fig.axes:
            assert re.search(r"\[.+\]$", ax.get_ylabel()), ax.get_title()
            assert re.search(r"\[.+\]$", ax.get_xlabel()), ax.get_title()
        for text in _texts(fig):
            assert "_" not in _outside_math(text), text
        pyplot().close(fig)


def test_one_style_for_every_figure(locus30):
    import matplotlib

    fig = root_locus_figure(locus30)
    for key, value in STYLE.items():
        assert matplotlib.rcParams[key] == value, key
    sizes = {t.get_fontsize() for ax in fig.axes for t in (ax.title, ax.xaxis.label, ax.yaxis.label)}
    assert sizes == {STYLE["axes.titlesize"]}
    pyplot().close(fig)


def test_the_cli_and_the_report_draw_the_same_figure(locus30):
    from appell.papers.cao2024.plugins import PaperLocus

    a, b = PaperLocus(locus30).figure(), root_locus_figure(locus30)
    assert a._suptitle.get_text() == b._suptitle.get_text()
    assert [ax.get_title() for ax in a.axes] == [ax.get_title() for ax in b.axes]
    pyplot().close(a)
    pyplot().close(b)
