"""A gain axis over a base scenario that leaves the gains to the model (found by hypothesis)."""

from __future__ import annotations

from appell.models.unicycle import Unicycle
from appell.sweep.spec import spec_from_dict


def test_a_gain_axis_starts_from_the_model_default_gains():
    spec = spec_from_dict({"axes": {"controller.p_w": {"values": [0.0, 7.5]}}}, "sweep.toml")
    defaults = list(Unicycle.pd_default_gains)
    i = Unicycle.gain_names().index("p_w")
    for run, value in enumerate((0.0, 7.5)):
        gains = list(spec.scenario(run).controller.gains)
        assert gains[i] == value
        assert gains[:i] + gains[i + 1 :] == defaults[:i] + defaults[i + 1 :]
