"""The cloth world's physics and contract: outcome order, determinism, slip, release, the
disturbance test, the variability drawn from the seed, batches in worker processes, the gymnasium
environment and the command line.

Each rollout takes about half a second; the worlds (models and start states) are built once per module.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.outcome import objective
from knitcap.policy.spline import Policy
from knitcap.worlds.base import BatchWorld, Describable, World, make_world
from knitcap.worlds.cloth.world import ClothWorld

LOW, BAND, HIGH = 0.3, 0.8, 1.3


def constant(phi: float) -> Policy:
    return Policy(np.full(6, phi))


def without_wall_time(o) -> dict:
    d = o.to_dict()
    d["details"].pop("wall_time")
    return d


@pytest.fixture(scope="module")
def world() -> ClothWorld:
    return ClothWorld.from_params(variability="none", workers=0)


@pytest.fixture(scope="module")
def outcomes(world: ClothWorld) -> dict[float, object]:
    return {phi: world.rollout(constant(phi)) for phi in (LOW, BAND, HIGH)}


def test_the_world_keeps_the_protocols_and_the_registry_builds_it() -> None:
    w = make_world("cloth", variability="none", workers=0)
    assert isinstance(w, World) and isinstance(w, BatchWorld) and isinstance(w, Describable)
    d = w.describe()
    assert d["world"] == "cloth" and d["variability"]["perception"] is False
    json.dumps(d)  # JSON values only
    with pytest.raises(KnitcapError, match="now 'variability'"):
        make_world("cloth", randomization={"friction": 0.1})


def test_low_slips_early_band_puts_the_cap_on_high_falls_off_at_release(outcomes: dict) -> None:
    low, band, high = outcomes[LOW], outcomes[BAND], outcomes[HIGH]
    assert low.label == "failed" and low.details["slip"] and low.theta_fail < 2.0
    assert band.succeeded and band.details["on_head"] and band.details["on_head_before_disturbance"]
    assert high.label == "failed" and not high.details["slip"] and high.theta_fail == pytest.approx(math.pi)
    # the objective orders them: success best, then the release failure, then the early slip
    assert objective(band) < objective(high) < objective(low)


def test_slip_is_a_pinch_force_above_the_threshold(world: ClothWorld, outcomes: dict) -> None:
    low = outcomes[LOW]
    assert low.details["peak_pinch_force"] >= world.params.slip_force
    assert outcomes[BAND].details["peak_pinch_force"] < world.params.slip_force
    strong = ClothWorld.from_params(slip_force=1000.0, variability="none", workers=0)
    held = strong.rollout(constant(LOW))
    assert not held.details["slip"]
    assert held.details["peak_pinch_force"] > world.params.slip_force


def test_release_lets_the_cap_go(outcomes: dict) -> None:
    high = outcomes[HIGH]
    assert high.details["on_head"] is False
    assert high.details["sim_time"] > 2.5  # the whole path was executed, then released


def test_a_strong_disturbance_throws_the_cap_off(outcomes: dict) -> None:
    w = ClothWorld.from_params(disturb_accel=40.0, disturb_time=0.6, variability="none", workers=0)
    shaken = w.rollout(constant(BAND))
    assert outcomes[BAND].succeeded
    assert shaken.details["on_head_before_disturbance"] is True
    assert shaken.label == "failed" and shaken.theta_fail == pytest.approx(math.pi)


def test_the_deterministic_world_ignores_the_seed(world: ClothWorld, outcomes: dict) -> None:
    again = world.rollout(constant(BAND), seed=123)
    assert (
        without_wall_time(again)["details"] | {"seed": None} == without_wall_time(outcomes[BAND])["details"]
    )


def test_variability_depends_on_the_seed_only_and_restores_the_model() -> None:
    w = ClothWorld.from_params(workers=0)
    sim = w.sim
    friction0, stiffness0 = sim.model.geom_friction.copy(), sim.model.flex_stiffness.copy()
    a = w.rollout(constant(LOW), seed=5)
    b = w.rollout(constant(LOW), seed=5)
    c = w.rollout(constant(LOW), seed=6)
    assert without_wall_time(a) == without_wall_time(b)
    assert a.details["conditions"] != c.details["conditions"] and a.details["seed"] == 5
    cond = a.details["conditions"]
    assert 0.6 <= cond["head_friction"] <= 1.0 and cond["perception"] is not None
    # the model's own friction and stiffness are back after every rollout
    np.testing.assert_array_equal(sim.model.geom_friction, friction0)
    np.testing.assert_array_equal(sim.model.flex_stiffness, stiffness0)
    # seed None: the nominal world, as the deterministic one
    nominal = w.rollout(constant(LOW))
    assert nominal.details["conditions"]["perception"] is None


def test_batch_in_worker_processes_matches_sequential() -> None:
    seq = ClothWorld.from_params(workers=0)
    want = [seq.rollout(constant(LOW), seed=s) for s in (1, 2)]
    with ClothWorld.from_params(workers=2) as w:
        batch = w.rollout_batch([constant(LOW), constant(LOW)], [1, 2])
    for got, exp in zip(batch, want, strict=True):
        assert without_wall_time(got) == without_wall_time(exp)


def test_bad_controls_and_trajectories(world: ClothWorld) -> None:
    with pytest.raises(KnitcapError, match="outside"):
        world.rollout(np.array([0.5, 0.5, 2.0, 0.5]))
    from knitcap.worlds.cloth.heads import default_head

    other = ClothWorld(default_head(1.5))
    with pytest.raises(KnitcapError, match="hands hold the cap"):
        world.rollout_trajectory(other.trajectory(constant(BAND)))


def test_gymnasium_environment(outcomes: dict) -> None:
    import gymnasium

    import knitcap.worlds.registration  # noqa: F401

    env = gymnasium.make("knitcap/Cloth-v0", variability="none")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (3,)
    obs, reward, terminated, truncated, info = env.step(np.full(6, BAND))
    assert terminated and not truncated
    assert reward == -info["f"] == -objective(outcomes[BAND])
    env.close()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=300
    )


def test_rollout_command(tmp_path) -> None:
    r = _cli("rollout", "--world", "cloth", "--controls", "0.3,0.3,0.3,0.3,0.3,0.3", "--seed", "7", "--json")
    assert r.returncode == 0, r.stderr[-1500:]
    line = json.loads(r.stdout.strip().splitlines()[-1])
    assert line["seed"] == 7 and line["details"]["seed"] == 7 and line["outcome"] == "failed"
    assert line["world_params"]["path_duration"] == 2.5
    # the default world is the toy, the seed is drawn and printed
    r = _cli("rollout", "--controls", "0.7,0.8,0.6,0.8,0.6,0.7", "--json")
    assert r.returncode == 0, r.stderr[-1500:]
    line = json.loads(r.stdout.strip().splitlines()[-1])
    assert line["world"] == "toy" and isinstance(line["seed"], int)
    for args, needle in (
        (["--controls", "0.7,0.7,0.7,0.7", "--video", str(tmp_path / "v.gif")], "only apply to the cloth"),
        (["--world", "cloth", "--controls", "0.7,0.7,0.7,0.7", "--video", str(tmp_path / "v.avi")], ".gif"),
        (["--world", "cloth", "--controls", "0.7,0.7,0.7,0.7", "--duration", "-1"], "--duration"),
        (["--world", "moon", "--controls", "0.7,0.7,0.7,0.7"], "unknown world"),
        (["--world", "cloth", "--controls", "0.7,nan,0.7,0.7"], "finite"),
    ):
        r = _cli("rollout", *args)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_rollout_command_films_a_clip(tmp_path) -> None:
    clip = tmp_path / "slip.gif"
    r = _cli(
        "rollout", "--world", "cloth", "--controls", "0.3,0.3,0.3,0.3,0.3,0.3", "--seed", "1",
        "--deterministic", "--video", str(clip), "--json",
    )  # fmt: skip
    if r.returncode != 0 and "offscreen rendering failed" in r.stderr:
        pytest.skip("no offscreen OpenGL (MUJOCO_GL=egl needs libegl1)")
    assert r.returncode == 0, r.stderr[-1500:]
    line = json.loads(r.stdout.strip().splitlines()[-1])
    from PIL import Image

    with Image.open(clip) as img:
        assert img.n_frames == line["video_frames"] >= 10
