"""Inputs from real pipelines (issue 14, item 5): each kind written by its own library (rosbags,
plyfile, pypcd4, Pillow) and read back; extrinsics (item 6); multi-frame fusion (item 4)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import load_cloud, read_frames
from knitcap.head.depth_image import camera_info_of, depth_to_points, undistort_normalised, write_camera_info
from knitcap.head.formats import read_cloud_file
from knitcap.head.frames import load_extrinsics, transform_from_dict
from knitcap.head.fusion import fuse_frames
from knitcap.head.rosbag import parse_frames, pointcloud2_to_array, write_pointcloud2_bag

RNG = np.random.default_rng(3)
GRID = np.stack(np.meshgrid(np.linspace(-0.2, 0.2, 16), np.linspace(-0.1, 0.1, 12), indexing="xy"), -1)
ORGANISED = np.concatenate([GRID, 1.0 + 0.01 * GRID[..., :1]], axis=-1)  # (12, 16, 3), a tilted plane
ORGANISED[0, :3] = np.nan


# ------------------------------------------------------------------ ROS bags
@pytest.mark.parametrize("suffix", [".bag", ".db3", ".mcap"])
def test_bags_written_by_rosbags_read_back(tmp_path, suffix):
    clouds = [ORGANISED + 0.001 * k for k in range(4)]
    path = write_pointcloud2_bag(
        tmp_path / f"rec{suffix}", clouds, topic="/cam/points", frame_id="cam_optical_frame"
    )
    assert path.exists()
    frames = read_frames(path, topic="/cam/points", frames=slice(1, 3))
    assert len(frames) == 2 and frames[0].frame_id == "cam_optical_frame"
    assert frames[0].points.shape == (12, 16, 3)
    np.testing.assert_allclose(frames[1].points, clouds[2].astype(np.float32), equal_nan=True)
    np.testing.assert_array_equal(frames[0].viewpoint, [0, 0, 0])
    only = read_frames(path, topic=None, frames=slice(3, 4))  # the only PointCloud2 topic
    np.testing.assert_allclose(only[0].points, clouds[3].astype(np.float32), equal_nan=True)


def test_bag_errors_are_one_line(tmp_path):
    path = write_pointcloud2_bag(tmp_path / "r.bag", [ORGANISED], topic="/a")
    with pytest.raises(KnitcapError, match=r"no topic '/b'.*PointCloud2 topics: /a"):
        read_frames(path, topic="/b")
    with pytest.raises(KnitcapError, match="has 1 messages"):
        read_frames(path, topic="/a", frames=slice(1, 2))
    bad = tmp_path / "junk.bag"
    bad.write_bytes(b"#ROSBAG V2.0\nnot really")
    with pytest.raises(KnitcapError, match="not a readable ROS bag") as err:
        read_frames(bad, topic="/a")
    assert "\n" not in str(err.value)
    with pytest.raises(KnitcapError, match="K:L"):
        parse_frames(None, "3")
    with pytest.raises(KnitcapError, match="--frames L must be an integer in"):
        parse_frames(None, "5:2")
    with pytest.raises(KnitcapError, match="not both"):
        parse_frames(1, "0:2")


def test_pointcloud2_with_padding_float64_and_big_endian():
    """A message laid out by hand (x, y, z float64 big-endian at offsets 8, 0, 16, padding, row padding)."""
    from types import SimpleNamespace as NS

    pts = RNG.normal(size=(2, 3, 3))
    step, row = 32, 3 * 32 + 8
    buf = np.zeros((2, row), np.uint8)
    for r in range(2):
        for c in range(3):
            rec = np.zeros(step, np.uint8)
            for k, off in zip(range(3), (8, 0, 16), strict=True):
                rec[off : off + 8] = np.frombuffer(np.array(pts[r, c, k], ">f8").tobytes(), np.uint8)
            buf[r, c * step : (c + 1) * step] = rec
    fields = [NS(name=n, offset=o, datatype=8, count=1) for n, o in (("x", 8), ("y", 0), ("z", 16))]
    msg = NS(
        fields=fields, height=2, width=3, point_step=step, row_step=row, is_bigendian=True, data=buf.ravel()
    )
    np.testing.assert_array_equal(pointcloud2_to_array(msg), pts)


# ------------------------------------------------------------------ depth PNG + CameraInfo
def test_depth_png_with_camera_info_ros1_spelling(tmp_path):
    from PIL import Image

    depth_mm = np.full((30, 40), 900, np.uint16)
    depth_mm[5:10, 5:10] = 0  # no reading
    png = tmp_path / "d.png"
    Image.fromarray(depth_mm).save(png)
    info = {
        "header": {"frame_id": "cam_depth_optical_frame"},
        "width": 40,
        "height": 30,
        "K": [50.0, 0, 19.5, 0, 60.0, 14.5, 0, 0, 1],
        "D": [0, 0, 0, 0, 0],
        "distortion_model": "plumb_bob",
    }
    (tmp_path / "d.png.camera_info.json").write_text(json.dumps(info))
    [frame] = read_frames(png)
    assert frame.frame_id == "cam_depth_optical_frame"
    p = frame.points
    assert np.isnan(p[7, 7]).all() and np.isfinite(p[0, 0]).all()
    # independent back-projection: x = (u - cx) z / fx
    np.testing.assert_allclose(p[3, 30], [(30 - 19.5) * 0.9 / 50.0, (3 - 14.5) * 0.9 / 60.0, 0.9])
    with pytest.raises(KnitcapError, match="optical frame"):
        load_cloud(png)  # no axis is up in an optical frame
    cloud = load_cloud(png, up="-y")
    assert cloud.frame_id == "cam_depth_optical_frame" and len(cloud) == 30 * 40 - 25


def test_depth_png_errors(tmp_path):
    from PIL import Image

    png = tmp_path / "rgb.png"
    Image.fromarray(np.zeros((4, 5, 3), np.uint8)).save(png)
    write_camera_info(tmp_path / "rgb.png.camera_info.json", camera_info_of(5, 4, 10, 10, 2, 2, "c"))
    with pytest.raises(KnitcapError, match="16-bit"):
        read_frames(png)
    Image.fromarray(np.zeros((6, 5), np.uint16)).save(png)
    with pytest.raises(KnitcapError, match="camera info says 5 x 4"):
        read_frames(png)
    with pytest.raises(KnitcapError, match="camera info not found"):
        read_frames(png, camera_info=tmp_path / "none.json")


def test_undistortion_inverts_the_plumb_bob_model():
    d = np.array([-0.2, 0.05, 0.001, -0.002, 0.01])
    xu, yu = np.meshgrid(np.linspace(-0.5, 0.5, 9), np.linspace(-0.4, 0.4, 7))
    r2 = xu**2 + yu**2
    radial = 1 + d[0] * r2 + d[1] * r2**2 + d[4] * r2**3
    xd = xu * radial + 2 * d[2] * xu * yu + d[3] * (r2 + 2 * xu**2)
    yd = yu * radial + d[2] * (r2 + 2 * yu**2) + 2 * d[3] * xu * yu
    x, y = undistort_normalised(xd, yd, d, iterations=30)
    np.testing.assert_allclose(x, xu, atol=1e-9)
    np.testing.assert_allclose(y, yu, atol=1e-9)
    info = camera_info_of(3, 2, 100, 100, 1, 0.5, "c")
    assert depth_to_points(np.ones((2, 3)), info).shape == (2, 3, 3)


# ------------------------------------------------------------------ PLY (plyfile) and PCD (pypcd4)
@pytest.mark.parametrize("text", [True, False])
@pytest.mark.parametrize("order", ["<", ">"])
def test_ply_written_by_plyfile_with_extra_properties(tmp_path, text, order):
    from plyfile import PlyData, PlyElement

    pts = RNG.normal(size=(50, 3))
    rec = np.empty(50, dtype=[("red", "u1"), ("x", "f8"), ("y", "f8"), ("z", "f8"), ("intensity", "f4")])
    rec["red"], rec["intensity"] = 7, 0.5
    rec["x"], rec["y"], rec["z"] = pts.T
    path = tmp_path / "c.ply"
    PlyData(
        [PlyElement.describe(rec, "vertex")], text=text, byte_order=order, comments=["viewpoint 1 2 3"]
    ).write(str(path))
    raw = read_cloud_file(path)
    np.testing.assert_allclose(raw.points, pts, rtol=1e-12 if not text else 1e-6)
    np.testing.assert_array_equal(raw.viewpoint, [1, 2, 3])


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_organised_pcd_written_by_pypcd4_reads_back(tmp_path, encoding):
    from pypcd4 import Encoding, PointCloud

    org = np.tile(ORGANISED, (4, 4, 1))  # compressible: LZF then really compresses
    flat = org.reshape(-1, 3).astype(np.float32)
    pc = PointCloud.from_points(
        [flat[:, 0], flat[:, 1], flat[:, 2], np.ones(len(flat), np.float32)],
        ("x", "y", "z", "intensity"),
        (np.float32,) * 4,
    )
    pc.metadata.width, pc.metadata.height = org.shape[1], org.shape[0]
    pc.metadata.viewpoint = (0.0, 0.5, 1.0, 1.0, 0.0, 0.0, 0.0)
    path = tmp_path / "c.pcd"
    pc.save(path, encoding=Encoding(encoding))
    if encoding == "binary_compressed":
        assert b"DATA binary_compressed" in path.read_bytes()[:400]
    raw = read_cloud_file(path)
    assert raw.points.shape == org.shape
    np.testing.assert_allclose(raw.points, flat.reshape(org.shape), rtol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(raw.viewpoint, [0.0, 0.5, 1.0])


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        (
            "t.pcd",
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 10\nHEIGHT 1\n"
            b"POINTS 10\nDATA binary\n\x00\x00",
            "truncated or malformed",
        ),
        (
            "n.pcd",
            b"VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
            b"DATA ascii\n1 2\n",
            "no x, y, z",
        ),
        (
            "t.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n\x00\x00\x00",
            "truncated or malformed",
        ),
        ("h.ply", b"ply\nformat nonsense 1.0\nend_header\n", "malformed PLY header"),
    ],
)
def test_malformed_files_keep_one_line_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(KnitcapError, match=message) as err:
        read_cloud_file(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


# ------------------------------------------------------------------ extrinsics
def test_three_extrinsics_forms_agree(tmp_path):
    q = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_quat()
    t = [0.5, -0.2, 1.1]
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q).as_matrix()
    m[:3, 3] = t
    forms = [
        {"parent_frame": "base_link", "child_frame": "cam", "matrix": m.tolist()},
        {"parent_frame": "base_link", "child_frame": "cam", "translation": t, "quaternion_xyzw": q.tolist()},
        {
            "parent_frame": "base_link",
            "child_frame": "cam",
            "units": "mm",
            "translation": [1000 * v for v in t],
            "rotation": q.tolist(),
        },
        {
            "header": {"frame_id": "base_link"},
            "child_frame_id": "cam",
            "transform": {
                "translation": dict(zip("xyz", t, strict=True)),
                "rotation": dict(zip("xyzw", q, strict=True)),
            },
        },
    ]
    got = [transform_from_dict(f) for f in forms]
    for g in got:
        np.testing.assert_allclose(g.matrix, m, atol=1e-12)
        assert (g.parent, g.child) == ("base_link", "cam")
    p = RNG.normal(size=(5, 3))
    np.testing.assert_allclose(got[0].apply(p), p @ m[:3, :3].T + t)
    path = tmp_path / "e.json"
    path.write_text(json.dumps(forms[0]))
    assert load_extrinsics(path).parent == "base_link"


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        (
            {
                "parent_frame": "b",
                "child_frame": "c",
                "translation": [0, 0, 0],
                "quaternion_xyzw": [0, 0, 0, 2],
            },
            "norm 2",
        ),
        ({"parent_frame": "b", "child_frame": "c", "matrix": (2 * np.eye(4)).tolist()}, "last row"),
        (
            {
                "parent_frame": "b",
                "child_frame": "c",
                "translation": [500, 0, 0],
                "quaternion_xyzw": [0, 0, 0, 1],
            },
            "millimetres",
        ),
        (
            {
                "parent_frame": "b b",
                "child_frame": "c",
                "translation": [0, 0, 0],
                "quaternion_xyzw": [0, 0, 0, 1],
            },
            "no spaces",
        ),
        (
            {
                "parent_frame": "b",
                "child_frame": "b",
                "translation": [0, 0, 0],
                "quaternion_xyzw": [0, 0, 0, 1],
            },
            "both",
        ),
        ({"parent_frame": "b", "child_frame": "c"}, "give a 4 x 4 matrix"),
    ],
)
def test_bad_extrinsics_are_refused(doc, needle):
    with pytest.raises(KnitcapError, match=needle):
        transform_from_dict(doc)


def test_extrinsics_map_the_cloud_into_the_base_frame(tmp_path):
    cam = transform_from_dict(
        {
            "parent_frame": "base_link",
            "child_frame": "cam_optical",
            "translation": [1, 2, 3],
            "quaternion_xyzw": Rotation.from_euler("x", -135, degrees=True).as_quat().tolist(),
        }
    )
    path = write_pointcloud2_bag(tmp_path / "r.bag", [ORGANISED], frame_id="cam_optical")
    cloud = load_cloud(path, extrinsics=cam)
    assert cloud.frame_id == "base_link" and cloud.camera2base is cam
    np.testing.assert_allclose(cloud.viewpoint, [1, 2, 3])
    valid = ORGANISED.reshape(-1, 3)[np.all(np.isfinite(ORGANISED.reshape(-1, 3)), axis=1)]
    np.testing.assert_allclose(cloud.points, cam.apply(valid.astype(np.float32)), atol=1e-6)
    other = transform_from_dict(
        {
            "parent_frame": "base_link",
            "child_frame": "elsewhere",
            "translation": [0, 0, 0],
            "quaternion_xyzw": [0, 0, 0, 1],
        }
    )
    with pytest.raises(KnitcapError, match="but the cloud is in cam_optical"):
        load_cloud(path, extrinsics=other)


# ------------------------------------------------------------------ fusion
def test_per_pixel_median_fusion():
    truth = np.tile(ORGANISED, (2, 2, 1))
    frames = []
    for k in range(5):
        f = truth * (1.0 + RNG.normal(0, 0.002, truth.shape[:2]))[..., None]  # noise along each pixel's ray
        if k < 2:
            f[3, 3] = np.nan  # a dropout in 2 of 5 frames: kept
        if k < 3:
            f[4, 4] = 0.0  # "no return" in 3 of 5: dropped
        frames.append(f)
    fused = fuse_frames(frames)
    assert np.all(np.isfinite(fused[3, 3])) and np.all(np.isnan(fused[4, 4]))
    stack = np.stack(frames)
    np.testing.assert_allclose(fused[5, 5], np.median(stack[:, 5, 5], axis=0))
    ok = (
        np.all(np.isfinite(fused), axis=-1)
        & np.all(np.isfinite(stack), axis=(0, -1))
        & np.all(stack != 0, axis=(0, -1))
    )
    err_fused = np.abs(fused[ok] - truth[ok]).mean()
    err_one = np.abs(frames[0][ok] - truth[ok]).mean()
    assert err_fused < 0.7 * err_one
    stacked = fuse_frames([np.ones((4, 3)), np.ones((2, 3))])  # unorganised: concatenated
    assert stacked.shape == (6, 3)
