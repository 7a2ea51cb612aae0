"""The cloth world's per-rollout variability: draws from the seed, ranges, the perceived head, and
its effect on the compiled model (friction, stiffness, the grips)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy
from knitcap.worlds.cloth.variability import (
    DETERMINISTIC,
    NOMINAL,
    PERCEPTION_ERROR,
    Conditions,
    Variability,
)

RIM = 0.072


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_draws_are_seeded_and_inside_the_ranges(seed: int) -> None:
    v = Variability()
    c = v.draw(seed, RIM)
    assert c == v.draw(seed, RIM)
    assert v.head_friction[0] <= c.head_friction <= v.head_friction[1]
    lo, hi = (x / 0.8 for x in v.finger_friction)
    assert lo <= c.slip_factor <= hi
    assert v.cap_size[0] - 1e-12 <= c.cap_scale <= v.cap_size[1] + 1e-12
    assert abs(round(c.cap_scale / v.cap_size_step) * v.cap_size_step - c.cap_scale) < 1e-9
    assert v.stiffness[0] <= c.stiffness <= v.stiffness[1]
    for along, over in c.grip_offsets:
        assert abs(along) <= v.rim_offset + RIM * v.twist + 1e-12
        assert v.depth[0] <= over <= v.depth[1]
    assert set(c.perception) == set(PERCEPTION_ERROR)


def test_switching_one_source_off_leaves_the_others_draws() -> None:
    full = Variability().draw(42, RIM)
    no_friction = Variability(head_friction=None).draw(42, RIM)
    assert no_friction.head_friction is None
    assert (no_friction.stiffness, no_friction.grip_offsets, no_friction.perception) == (
        full.stiffness,
        full.grip_offsets,
        full.perception,
    )
    assert Variability().draw(1, RIM) != Variability().draw(2, RIM)


def test_the_deterministic_mode_and_seed_none_are_nominal() -> None:
    assert DETERMINISTIC.draw(7, RIM) == NOMINAL and Variability().draw(None, RIM) == NOMINAL
    assert not DETERMINISTIC.enabled and Variability().enabled
    assert NOMINAL.nominal_physics and not Variability().draw(3, RIM).nominal_physics
    assert Variability.from_value("none") is DETERMINISTIC and Variability.from_value(None) == Variability()
    custom = Variability.from_value({"head_friction": [0.7, 0.9], "perception": False})
    assert custom.head_friction == (0.7, 0.9) and custom.perception is False
    assert Variability.from_value(custom.to_dict()) == custom


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ({"head_friction": [0.9, 0.5]}, "head_friction must satisfy"),
        ({"cap_size": [0.5, 1.0]}, "cap_size must satisfy"),
        ({"rim_offset": -0.001}, "rim_offset"),
        ({"twist": float("nan")}, "twist"),
        ({"perception": "yes"}, "perception must be"),
        ({"stiffness": "soft"}, "stiffness must be"),
        ({"gravity": 1}, "unknown variability"),
        ({"schema": "other/1"}, "schema"),
        (3.5, "variability must be"),
    ],
)
def test_bad_variability_is_one_line(value, match: str) -> None:
    with pytest.raises(KnitcapError, match=match) as info:
        Variability.from_value(value)
    assert "\n" not in str(info.value)


def test_the_perceived_head_is_the_measured_error_applied_in_the_head_frame() -> None:
    from scipy.spatial.transform import Rotation

    from knitcap.worlds.cloth.heads import default_head

    e = default_head().ellipsoid
    err = {k: 0.0 for k in PERCEPTION_ERROR} | {
        "du": 0.002,
        "dw": -0.001,
        "log_a": math.log(1.02),
        "rot_w": 0.03,
    }
    p = Conditions(perception=err).perceived(e)
    np.testing.assert_allclose(p.center, e.center + 0.002 * e.u - 0.001 * e.w, atol=1e-15)
    np.testing.assert_allclose(p.semi_axes, e.semi_axes * [1.02, 1.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(p.head2world, e.head2world @ Rotation.from_rotvec([0, 0, 0.03]).as_matrix())
    assert NOMINAL.perceived(e) is e


# ----------------------------------------------------------------------------- on the compiled model
@pytest.fixture(scope="module")
def world():
    from knitcap.worlds.cloth.world import ClothWorld

    return ClothWorld.from_params(workers=0)


def test_stiffness_factor_equals_a_model_compiled_with_that_modulus(world) -> None:
    from knitcap.worlds.cloth.world import ClothWorld

    sim = world.sim
    sim.apply(Conditions(stiffness=1.25, head_friction=0.55))
    try:
        other = ClothWorld.from_params(workers=0, cap_young=world.params.cap_young * 1.25).sim.model
        np.testing.assert_allclose(sim.model.flex_stiffness, other.flex_stiffness, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(sim.model.flex_bending, other.flex_bending, rtol=1e-9, atol=1e-12)
        head = sim._head_geoms
        assert np.all(sim.model.geom_friction[head, 0] == 0.55) and sim.model.flex_friction[0, 0] == 0.55
    finally:
        sim.apply(NOMINAL)
    assert sim.model.flex_friction[0, 0] == world.params.friction


def test_a_grip_offset_holds_the_rim_vertex_there_in_the_hand_frame(world) -> None:
    import mujoco

    cond = Conditions(grip_offsets=((0.008, 0.010), (-0.006, 0.004)))
    sim = world.sim_for(1.0)
    policy = Policy(np.full(6, 0.3))
    traj = world.trajectory(policy, cond)
    sim.apply(cond)
    sim.reset()
    anchors = sim.grip_anchors(traj, cond)
    seen = []

    def observer(phase: str, t: float, m, d) -> None:
        if phase == "path" and 0.2 <= t <= 0.4:
            for h, v in enumerate(sim.layout.pinch_vertices):
                rot = np.zeros(9)
                mujoco.mju_quat2Mat(rot, d.mocap_quat[h])
                seen.append(
                    np.linalg.norm(d.flexvert_xpos[v] - (d.mocap_pos[h] + rot.reshape(3, 3) @ anchors[h]))
                )

    world.run(sim, traj, policy.phi_mean(), cond, observer=observer)
    assert seen and max(seen) < 0.003  # the stiff pinch keeps the vertex within millimetres
    assert np.linalg.norm(anchors[0]) == pytest.approx(math.hypot(0.008, 0.010), rel=0.02)


def test_the_perception_model_is_the_committed_measurement() -> None:
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "results" / "cloth-perception-model.json"
    data = json.loads(path.read_text())
    mean, sd = data["mean"], data["sd"]
    for key, (m, s) in PERCEPTION_ERROR.items():
        src = "log_b" if key == "log_bc" else key
        assert (m, s) == (mean[src], sd[src]), key
    assert mean["log_b"] == mean["log_c"] and data["trials"] == 10
