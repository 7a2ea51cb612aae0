"""Cloud input/output: every format against an independent writer or reader, and the rules for
invalid points, units, up axes and viewpoints."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import (
    load_cloud,
    looks_like_millimetres,
    read_points,
    up_rotation,
    write_cloud,
    write_pcd,
    write_ply,
)

RNG = np.random.default_rng(0)
PTS = RNG.normal(size=(500, 3)).astype(np.float32).astype(float)


@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_ply_written_by_trimesh_reads_back(tmp_path, encoding):
    path = tmp_path / "c.ply"
    trimesh.PointCloud(PTS).export(path, encoding=encoding)
    pts, _ = read_points(path)
    assert np.allclose(pts, PTS, atol=1e-6)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_we_write_trimesh_reads(tmp_path, binary):
    path = tmp_path / "c.ply"
    write_ply(path, PTS, viewpoint=[1, 2, 3], binary=binary)
    other = trimesh.load(path)
    assert np.allclose(np.asarray(other.vertices), PTS, atol=1e-6)
    pts, vp = read_points(path)
    assert np.allclose(pts, PTS, atol=1e-6)
    assert np.allclose(vp, [1, 2, 3])


def test_big_endian_ply_with_extra_properties(tmp_path):
    header = (
        b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty uchar red\nproperty double x\n"
        b"property double y\nproperty double z\nproperty float intensity\nend_header\n"
    )
    body = struct.pack(">Bdddf", 7, 1.5, -2.0, 3.25, 0.5) + struct.pack(">Bdddf", 9, 0.0, 4.0, 5.0, 1.0)
    path = tmp_path / "be.ply"
    path.write_bytes(header + body)
    pts, _ = read_points(path)
    assert np.array_equal(pts, [[1.5, -2.0, 3.25], [0.0, 4.0, 5.0]])


def test_pcd_ascii_by_hand(tmp_path):
    text = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0.5 0.25 1 1 0 0 0\nPOINTS 3\nDATA ascii\n"
        "1 2 3 0\nnan nan nan 0\n0.1 0.2 0.3 0\n"
    )
    path = tmp_path / "a.pcd"
    path.write_text(text)
    cloud = load_cloud(path)
    assert np.allclose(cloud.points, [[1, 2, 3], [0.1, 0.2, 0.3]])
    assert np.allclose(cloud.viewpoint, [0.5, 0.25, 1.0])
    assert cloud.n_read == 3


def test_pcd_binary_by_hand_and_our_writer(tmp_path):
    header = (
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
        b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA binary\n"
    )
    path = tmp_path / "b.pcd"
    path.write_bytes(header + struct.pack("<6f", 1, 2, 3, 4, 5, 6))
    pts, _ = read_points(path)
    assert np.array_equal(pts, [[1, 2, 3], [4, 5, 6]])
    organised = PTS[:480].reshape(20, 24, 3)
    write_pcd(path, organised.reshape(-1, 3), viewpoint=[0, 1, 0], organized_shape=(20, 24))
    again, vp = read_points(path)
    assert np.allclose(again, organised.reshape(-1, 3), atol=1e-6)
    assert np.allclose(vp, [0, 1, 0])


def test_organised_npz_and_npy_drop_nan_and_zero_points(tmp_path):
    grid = RNG.normal(size=(48, 64, 3))
    grid[0, :5] = np.nan
    grid[1, :7] = 0.0
    grid[2, 0, 1] = np.inf
    path = tmp_path / "o.npz"
    np.savez(path, points=grid, viewpoint=np.array([0.0, 0.0, 2.0]))
    cloud = load_cloud(path)
    assert len(cloud) == 48 * 64 - 5 - 7 - 1
    assert np.allclose(cloud.viewpoint, [0.0, 0.0, 2.0])
    np.save(tmp_path / "n.npy", PTS)
    assert np.allclose(load_cloud(tmp_path / "n.npy").points, PTS)


def test_xyz_text_with_commas_and_comments(tmp_path):
    path = tmp_path / "c.xyz"
    path.write_text("# a comment\n1, 2, 3\n4 5 6 99\n\n7;8;9  # trailing\n")
    pts, _ = read_points(path)
    assert np.array_equal(pts, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])


def test_millimetres_warning_and_units(tmp_path):
    path = tmp_path / "mm.npy"
    np.save(path, PTS * 0.1 * 1000.0 + [0, 0, 900.0])  # a 10 cm blob, written in mm
    assert looks_like_millimetres(np.load(path))
    as_m = load_cloud(path)
    assert as_m.warnings and "millimetres" in as_m.warnings[0]
    as_mm = load_cloud(path, units="mm")
    assert not as_mm.warnings
    assert np.allclose(as_mm.points, np.load(path) / 1000.0)
    assert not looks_like_millimetres(PTS)


def test_up_axis_and_viewpoint_override(tmp_path):
    path = tmp_path / "y.npy"
    pts = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.save(path, pts)
    cloud = load_cloud(path, up="y", viewpoint=[0.0, 2.0, 0.0])
    assert np.allclose(cloud.points[0], [0, 0, 1])  # the old +y is the new +z
    assert np.allclose(cloud.viewpoint, [0, 0, 2])
    assert np.allclose(np.linalg.norm(cloud.points, axis=1), 1.0)
    assert np.allclose(cloud.points @ cloud.cloud2fit, pts)


@given(arrays(np.float64, 3, elements=st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_up_rotation_is_a_rotation_taking_up_to_z(v):
    rot = up_rotation(v)
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    assert np.allclose(rot @ (v / np.linalg.norm(v)), [0, 0, 1], atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    arrays(np.float32, st.tuples(st.integers(1, 40), st.just(3)), elements=st.floats(-100, 100, width=32)),
    st.sampled_from([".ply", ".pcd", ".npy", ".npz", ".xyz"]),
)
def test_round_trip_every_format(tmp_path_factory, pts, suffix):
    path = tmp_path_factory.mktemp("rt") / f"c{suffix}"
    write_cloud(path, pts.astype(float))
    back, _ = read_points(path)
    assert np.allclose(back, pts, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("empty.ply", b"", "empty"),
        ("bad.ply", b"ply\nformat ascii 1.0\nend_header\n", "no vertex"),
        ("bad.pcd", b"hello\n", "not a PCD"),
        ("bad.xyz", b"1 2\n", "three numbers"),
        ("x.obj", b"v 1 2 3\n", "unknown cloud format"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(KnitcapError, match=message) as err:
        load_cloud(path)
    assert "\n" not in str(err.value)


def test_all_invalid_and_missing(tmp_path):
    path = tmp_path / "nan.npy"
    np.save(path, np.full((10, 3), np.nan))
    with pytest.raises(KnitcapError, match="all 10 points are invalid"):
        load_cloud(path)
    with pytest.raises(KnitcapError, match="not found"):
        load_cloud(tmp_path / "missing.ply")
