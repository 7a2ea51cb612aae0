"""The head file: units stated and converted, sizes no human head has refused (issue 12), round trips."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.head.model import HeadModel, load_head, save_head


def _doc(axes, units=None, center=(0.1, 0.2, 0.3)):
    d = {
        "schema": "knitcap.head/1",
        "center": list(center),
        "rotation": np.eye(3).tolist(),
        "semi_axes": list(axes),
        "nose_tip": [0.0, 0.11, 0.0],
        "symmetry_plane": {"point": [0.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]},
    }
    if units is not None:
        d["units"] = units
    return d


def test_written_files_say_metres_and_read_back(tmp_path):
    head = HeadModel.from_semi_axes(0.075, 0.1, 0.1, frame_id="base_link")
    save_head(head, tmp_path / "h.json")
    data = json.loads((tmp_path / "h.json").read_text())
    assert data["units"] == "m"
    back = load_head(tmp_path / "h.json")
    assert np.allclose(back.ellipsoid.semi_axes, [0.075, 0.1, 0.1]) and back.frame_id == "base_link"
    assert "units" not in back.extra


def test_millimetres_are_converted_on_load(tmp_path):
    mm = HeadModel.from_dict(_doc([75, 100, 100], "mm", center=(100.0, 200.0, 300.0)))
    m = HeadModel.from_dict(_doc([0.075, 0.1, 0.1], "m", center=(0.1, 0.2, 0.3)))
    assert np.allclose(mm.ellipsoid.semi_axes, m.ellipsoid.semi_axes)
    assert np.allclose(mm.ellipsoid.center, m.ellipsoid.center)
    assert np.allclose(mm.nose_tip, [0.0, 0.00011, 0.0])
    assert np.allclose(mm.symmetry_plane[1], [1, 0, 0])  # a direction is not scaled


def test_a_file_without_units_is_metres():
    head = HeadModel.from_dict(_doc([0.075, 0.1, 0.1]))
    assert head.ellipsoid.a == pytest.approx(0.075)


@pytest.mark.parametrize(
    ("axes", "units", "needle"),
    [
        ([75, 100, 100], "m", "look like millimetres"),
        ([75, 100, 100], None, "look like millimetres"),
        ([0.075, 0.1, 0.1], "mm", "not those of a human head"),
        ([0.075, 0.5, 0.1], "m", "[4, 20] cm"),
        ([0.075, 0.1, 0.1], "inch", 'units must be "m" or "mm"'),
    ],
)
def test_implausible_heads_are_refused_with_a_units_hint(axes, units, needle):
    with pytest.raises(KnitcapError) as err:
        HeadModel.from_dict(_doc(axes, units), source="h.json")
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_every_consumer_refuses_a_millimetre_head_given_as_metres(tmp_path):
    path = tmp_path / "mm.json"
    path.write_text(json.dumps(_doc([75, 100, 100], "m")))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "knitcap",
            "trajectory",
            "--head",
            str(path),
            "--controls",
            "0.9,0.8,0.7,0.7",
            "--out",
            str(tmp_path / "t.json"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "millimetres" in lines[0] and "Traceback" not in r.stderr
