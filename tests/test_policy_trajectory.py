"""DualArmTrajectory and its exports: values against eq. (2), and a round trip of every format."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.constraints import Constraints
from knitcap.policy.export import FORMATS, load_trajectory, save_trajectory, trajectory_to_ros
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory

HEAD = Ellipsoid.from_angles([0.1, 0.7, 0.3], 0.05, 0.0, -0.3, [0.075, 0.10, 0.10])
POLICY = Policy([0.9, 0.8, 0.7, 0.7, 0.8, 0.9])


def test_unconstrained_trajectory_follows_eq2_and_time_is_linear_in_theta():
    traj = DualArmTrajectory.from_policy(
        HEAD, POLICY, duration=8.0, samples=50, constraints=Constraints.none()
    )
    a, b, c = HEAD.semi_axes + 0.01
    th, ph = traj.theta, traj.phi
    for hand, sign in ((traj.right, 1), (traj.left, -1)):
        expect = (
            HEAD.center
            + np.outer(sign * a * np.sin(th) * np.cos(ph), HEAD.u)
            - np.outer(b * np.cos(th), HEAD.v)
            + np.outer(c * np.sin(th) * np.sin(ph), HEAD.w)
        )
        np.testing.assert_allclose(hand.position, expect, atol=1e-12)
    np.testing.assert_allclose(traj.t, 8.0 * traj.theta / np.pi)
    np.testing.assert_allclose(traj.phi, POLICY.phi(traj.theta))


def test_quaternions_match_the_frames_and_are_continuous():
    traj = DualArmTrajectory.from_policy(HEAD, POLICY, samples=80)
    for hand in (traj.left, traj.right):
        rot = Rotation.from_quat(hand.quaternion_xyzw).as_matrix()  # scipy reads x, y, z, w
        np.testing.assert_allclose(rot[:, :, 0], hand.o, atol=1e-12)
        np.testing.assert_allclose(rot[:, :, 1], hand.p, atol=1e-12)
        np.testing.assert_allclose(rot[:, :, 2], hand.n, atol=1e-12)
        assert np.all(np.sum(hand.quaternion_xyzw[1:] * hand.quaternion_xyzw[:-1], axis=1) > 0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_round_trips(tmp_path, fmt):
    traj = DualArmTrajectory.from_policy(HEAD, POLICY, samples=37, frame_id="camera_depth_optical_frame")
    path = tmp_path / f"traj.{'json' if fmt == 'ros' else fmt}"
    save_trajectory(traj, path, fmt)
    back = load_trajectory(path)
    assert back.frame_id == "camera_depth_optical_frame"
    np.testing.assert_allclose(back.t, traj.t, atol=1e-9)
    np.testing.assert_allclose(back.theta, traj.theta)
    for name in ("left", "right"):
        for key in ("position", "o", "p", "n", "quaternion_xyzw"):
            np.testing.assert_allclose(
                getattr(back.hand(name), key), getattr(traj.hand(name), key), atol=1e-12
            )


def test_ros_message_shape():
    traj = DualArmTrajectory.from_policy(HEAD, POLICY, samples=5, duration=2.5)
    msg = trajectory_to_ros(traj, ros_version=1)
    mdjt = msg["multi_dof_joint_trajectory"]
    assert mdjt["joint_names"] == ["left_tool", "right_tool"]
    assert mdjt["points"][-1]["time_from_start"] == {"secs": 2, "nsecs": 500000000}
    assert set(mdjt["points"][0]["transforms"][0]) == {"translation", "rotation"}
    assert len(msg["pose_arrays"]["left"]["poses"]) == 5
    json.dumps(msg)  # plain JSON, ready for roslibpy.Message
    assert trajectory_to_ros(traj)["multi_dof_joint_trajectory"]["points"][1]["time_from_start"] == {
        "sec": 0,
        "nanosec": 625000000,
    }


def test_bad_trajectory_parameters():
    with pytest.raises(KnitcapError, match="duration"):
        DualArmTrajectory.from_policy(HEAD, POLICY, duration=0)
    with pytest.raises(KnitcapError, match="samples"):
        DualArmTrajectory.from_policy(HEAD, POLICY, samples=1)
    with pytest.raises(KnitcapError, match="Delta"):
        DualArmTrajectory.from_policy(HEAD, POLICY, delta=np.nan)


def test_foreign_files_are_refused(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text('{"schema": "other/1"}')
    with pytest.raises(KnitcapError, match="schema"):
        load_trajectory(bad)
    (tmp_path / "y.csv").write_text("a,b\n1,2\n")
    with pytest.raises(KnitcapError, match="CSV"):
        load_trajectory(tmp_path / "y.csv")
