"""The head commands: render-depth -> fit-head -> a head file that trajectory reads; bad input exits 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from knitcap.cli import main
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS
from knitcap.head.model import load_head


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("head")
    cloud = d / "c.ply"
    assert (
        main(
            ["render-depth", "--mannequin", "--yaw", "10", "--head-position", "0.05,0,0", "--out", str(cloud)]
        )
        == 0
    )
    return d, cloud


def test_render_then_fit_writes_the_head_file(rendered, capsys):
    d, cloud = rendered
    truth = json.loads((d / "c.ply.truth.json").read_text())
    assert truth["schema"] == "knitcap.depth-truth/1"
    assert np.allclose(np.asarray(truth["head"]["center"]), [0.05, 0.0, 0.0])
    out = d / "h.json"
    code = main(
        ["fit-head", str(cloud), "--out", str(out), "--plot", str(d / "h.png"), "--history", str(d / "h.csv")]
    )
    assert code == 0
    head = load_head(out)
    data = json.loads(out.read_text())
    for key in ("center", "rotation", "semi_axes", "alpha", "beta", "gamma", "nose_tip", "symmetry_plane",
                "rmsd_upper_head", "rmsd_history"):  # fmt: skip
        assert key in data
    # 60 generations at least, then on until converged (or 200)
    fit = data["fit"]
    run = fit["generations_run"]
    assert fit["generations"] == GENERATIONS <= run <= MAX_GENERATIONS == fit["max_generations"]
    assert len(data["rmsd_history"]) == run + 1
    assert data["fit"]["converged"] is True or run == MAX_GENERATIONS
    assert data["fit"]["evaluations"] == 1 + 8 * run
    assert len((d / "h.csv").read_text().splitlines()) == 1 + run + 1  # the header, then index 0..run
    assert data["fit"]["outline_rays"] > 100  # the default --back outline found the head's outline
    printed = capsys.readouterr().out
    assert "rays graze the head" in printed
    # a PLY keeps no pixel grid, so the nose-hole check (one camera's organised image) is not run
    # on it, and says so (tests/test_head_nose_hole.py runs it on an organised .npy)
    assert data["face"]["nose_hole"]["checked"] is False
    assert "  nose hole   " not in printed
    assert data["fit"]["footprint_weights"] and "weighed by their footprints" in printed
    assert np.linalg.norm(head.ellipsoid.center - [0.05, 0.0, 0.0]) < 0.02
    assert (
        head.ellipsoid.v[1] > 0.9
    )  # v points from the back of the head to the face: +y turned by 10 degrees
    assert (d / "h.png").stat().st_size > 10_000
    assert (d / "h.csv").read_text().startswith("generation,rmsd_m")
    assert main(["trajectory", "--head", str(out), "--controls", "0.9,0.8,0.7,0.7,0.8,0.9",
                 "--out", str(d / "t.json")]) == 0  # fmt: skip


def test_a_fixed_budget_is_the_paper_s(rendered, tmp_path):
    """--max-generations equal to --generations: exactly that many generations, as the paper ran
    (30); the run is not said to have converged or not."""
    _, cloud = rendered
    out = tmp_path / "h.json"
    budget = ["--generations", "30", "--max-generations", "30"]
    assert main(["fit-head", str(cloud), "--out", str(out), *budget]) == 0
    fit = json.loads(out.read_text())["fit"]
    assert (fit["generations"], fit["generations_run"], fit["max_generations"]) == (30, 30, 30)
    assert fit["converged"] is None and fit["evaluations"] == 1 + 8 * 30


def test_the_budget_s_two_counts():
    """Without --max-generations the cap is 200, or --generations when that is more (a long fixed
    run asked for is not refused); a cap below --generations is."""
    from knitcap.cli.head_options import check_budget
    from knitcap.errors import KnitcapError

    assert check_budget(GENERATIONS, None) == (GENERATIONS, MAX_GENERATIONS)
    assert check_budget(300, None) == (300, 300)
    assert check_budget(30, 30) == (30, 30) and check_budget(30, 90) == (30, 90)
    with pytest.raises(KnitcapError, match=r"--max-generations \(20\) must be at least --generations \(30\)"):
        check_budget(30, 20)


def test_no_mirror_keeps_the_plane_the_measure_chose(rendered, tmp_path, capsys):
    """By default the head file records the plane's turn about the skull's centre (and fit-head
    prints it); with --no-mirror it records none, and the plane is the face finder's own."""
    _, cloud = rendered
    from knitcap.head.cloud_io import load_cloud
    from knitcap.head.face import find_face
    from knitcap.head.pipeline import face_search_points
    from knitcap.head.segment import segment_head

    outs = {}
    for flag in ([], ["--no-mirror"]):
        out = tmp_path / f"h{len(flag)}.json"
        assert main(["fit-head", str(cloud), "--out", str(out), "--generations", "5", *flag]) == 0
        outs[bool(flag)] = (json.loads(out.read_text()), capsys.readouterr().out)
    (on, printed_on), (off, printed_off) = outs[False], outs[True]
    assert on["face"]["mirror"]["n_points"] > 100 and off["face"]["mirror"] is None
    assert "about the skull's centre" in printed_on and "about the skull's centre" not in printed_off
    # the plane --no-mirror writes is the face finder's with mirror=False, found independently here
    pc = load_cloud(cloud)
    seg = segment_head(pc.points, pc.viewpoint)
    face = find_face(face_search_points(pc, seg.head_index, pc.viewpoint)[0], pc.viewpoint, mirror=False)

    def angle_deg(a, b):
        return float(np.degrees(np.arccos(np.clip(abs(np.asarray(a) @ np.asarray(b)), -1.0, 1.0))))

    # (the head file's plane normal is the fitted ellipsoid's u: the refinement turns it about w by
    # its gamma', which the head file records)
    n_on = np.asarray(on["symmetry_plane"]["normal"], float)
    n_off = np.asarray(off["symmetry_plane"]["normal"], float)
    g_on, g_off = (abs(h["fit"]["gamma_prime_deg"]) for h in (on, off))
    assert angle_deg(n_off, face.symmetry.normal) == pytest.approx(g_off, abs=0.05)
    assert angle_deg(n_on, n_off) == pytest.approx(
        abs(on["face"]["mirror"]["turn_deg"]), abs=0.1 + g_on + g_off
    )


def test_up_option_and_millimetres(rendered, tmp_path, capsys):
    _, cloud = rendered
    from knitcap.head.cloud_io import read_points

    pts, vp = read_points(cloud)
    # the same cloud with +y up, in millimetres
    swap = np.column_stack([pts[:, 0], pts[:, 2], -pts[:, 1]]) * 1000.0
    path = tmp_path / "mm.npy"
    np.save(path, swap)
    vp_mm = ",".join(f"{x:.3f}" for x in np.array([vp[0], vp[2], -vp[1]]) * 1000.0)
    code = main(
        [
            "fit-head",
            str(path),
            "--up",
            "y",
            "--units",
            "mm",
            "--viewpoint",
            vp_mm,
            "--out",
            str(tmp_path / "h.json"),
        ]
    )
    assert code == 0
    head = load_head(tmp_path / "h.json")
    assert head.ellipsoid.w[1] > 0.95  # w along the cloud's up (+y)
    capsys.readouterr()
    assert main(["fit-head", str(path), "--up", "y", "--out", str(tmp_path / "h2.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert any("warning" in e and "millimetres" in e for e in err)
    assert err[-1].startswith("knitcap: error:") and "millimetres" in err[-1]


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"", "empty"), (None, "invalid")],
)
def test_bad_clouds_exit_2_with_one_line(tmp_path, capsys, content, message):
    path = tmp_path / ("e.ply" if content is not None else "nan.npy")
    if content is None:
        np.save(path, np.full((50, 3), np.nan))
    else:
        path.write_bytes(content)
    assert main(["fit-head", str(path), "--out", str(tmp_path / "h.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("knitcap: error:") and message in err[0]
    assert not (tmp_path / "h.json").exists()


def test_render_depth_needs_exactly_one_source(tmp_path, capsys):
    assert main(["render-depth", "--out", str(tmp_path / "c.ply")]) == 2
    assert "exactly one" in capsys.readouterr().err
