"""The cloth world's policy head: the policy space on a perceived ellipsoid, the physics on the true head."""

from __future__ import annotations

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.model import HeadModel
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.heads import default_head
from knitcap.worlds.cloth.world import ClothWorld


def test_trajectory_follows_the_policy_head_and_travels_to_workers():
    truth = default_head()
    e = truth.ellipsoid
    perceived = HeadModel(
        Ellipsoid.from_angles(
            e.center + np.array([0.003, -0.002, 0.004]), 0.02, 0.0, 0.03, e.semi_axes * [1.02, 0.98, 0.98]
        )
    )
    world = ClothWorld.from_params(head=truth, policy_head=perceived, workers=0, variability="none")
    policy = Policy([0.8, 0.75, 0.7, 0.7, 0.75, 0.8])
    p = world.params
    expected = DualArmTrajectory.from_policy(
        perceived.ellipsoid, policy, duration=p.path_duration, samples=p.trajectory_samples, delta=p.delta
    )
    got = world.trajectory(policy)
    np.testing.assert_allclose(got.left.position, expected.left.position)
    np.testing.assert_allclose(got.right.quaternion_xyzw, expected.right.quaternion_xyzw)
    # the physics head is still the true one, and both reach the worker spec and the stored description
    assert world.sim.ellipsoid is truth.ellipsoid or np.allclose(world.sim.ellipsoid.center, e.center)
    spec = world.spec()
    assert np.allclose(spec["policy_head"]["center"], perceived.ellipsoid.center)
    assert world.describe()["policy_head"] is not None
    plain = ClothWorld.from_params(head=truth, workers=0)
    assert plain.spec()["policy_head"] is None


def test_a_perceived_head_a_few_mm_off_still_rolls_out_and_a_far_one_is_refused():
    truth = default_head()
    e = truth.ellipsoid
    near = HeadModel(
        Ellipsoid.from_rotation(e.center + np.array([0.002, -0.003, 0.002]), e.head2world, e.semi_axes)
    )
    world = ClothWorld.from_params(head=truth, policy_head=near, workers=0, variability="none")
    outcome = world.rollout(Policy(np.full(6, 0.75)))
    assert outcome.label in ("successful", "perfect")  # inside the band, 3.6 mm off
    far = HeadModel(
        Ellipsoid.from_rotation(e.center + np.array([0.0, -0.05, 0.0]), e.head2world, e.semi_axes)
    )
    with pytest.raises(KnitcapError, match=r"starts 5\.0 cm from"):
        far_world = ClothWorld.from_params(head=truth, policy_head=far, workers=0, variability="none")
        far_world.rollout(Policy(np.full(6, 0.75)))


def test_learn_cli_takes_a_policy_head_and_resumes_with_it(tmp_path):
    import json
    import subprocess
    import sys

    from knitcap.head.model import save_head

    truth = default_head()
    e = truth.ellipsoid
    save_head(truth, tmp_path / "true.json")
    perceived = HeadModel(
        Ellipsoid.from_rotation(e.center + np.array([0.002, 0.0, -0.002]), e.head2world, e.semi_axes)
    )
    save_head(perceived, tmp_path / "perceived.json")
    db = tmp_path / "s.sqlite"

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=600
        )

    heads = ["--head", str(tmp_path / "true.json"), "--policy-head", str(tmp_path / "perceived.json")]
    r = run(
        "learn", "--world", "cloth", *heads, "--seed", "3", "--max-rollouts", "9", "--db", str(db), "--json"
    )
    assert r.returncode == 0, r.stderr[-1500:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["rollouts"] == 9
    from knitcap.store import Store

    with Store(db, create=False) as store:
        rec = store.session(1)
        assert rec.world_params["policy_head"].endswith("perceived.json")
    r = run("learn", "--world", "toy", "--policy-head", str(tmp_path / "perceived.json"), "--db", str(db))
    assert r.returncode == 2 and "policy_head" in r.stderr and "Traceback" not in r.stderr
