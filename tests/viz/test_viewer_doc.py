"""The worked example of docs/viewer.md runs and draws what it declares."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_animation import viewer_data

DOC = Path(__file__).resolve().parents[2] / "docs" / "viewer.md"


def _example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    assert len(blocks) == 1, "docs/viewer.md should hold exactly one python example"
    return blocks[0]


def test_viewer_doc_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "viewer_doc_example"}
    exec(compile(_example(), str(DOC), "exec"), namespace)
    assert capsys.readouterr().out.strip() == "sled.html sled.gif"
    data = viewer_data(tmp_path / "sled.html")
    (body,) = data["scene"]["bodies"]
    assert body["name"] == "sled"
    assert [p["kind"] for p in body["primitives"]] == ["box", "rod", "rod", "sphere"]
    assert body["primitives"][0]["size"] == pytest.approx([1.0, 0.4, 0.05])  # L = 1 m
    # the sled goes once round the 2 m circle and comes back; psi is plotted in degrees
    p = np.reshape(data["frames"]["bodies"][0]["p"], (-1, 3))
    assert np.max(p[:, 1]) == pytest.approx(4.0, abs=1e-3)
    np.testing.assert_allclose(p[-1, :2], [0.0, 0.0], atol=1e-3)
    (group,) = data["plots"]["groups"]
    assert group["label"] == "psi (deg)" and group["series"][0]["values"][-1] == pytest.approx(360.0)
    with Image.open(tmp_path / "sled.gif") as im:
        assert im.n_frames == 31
