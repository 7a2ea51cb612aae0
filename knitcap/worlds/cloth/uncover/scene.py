"""The cloth model with the uncovering finger, edited with :class:`mujoco.MjSpec`, and the copy of
a :class:`~knitcap.worlds.cloth.sim.ClothSim`'s state (and its rollout's conditions) into it."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]

FINGER_NAME = "uncover_finger"
FINGER_EQ_NAME = "uncover_pinch"
#: the hands' stiff pinch (see docs/cloth-world.md): solref, solimp
PINCH_SOLREF = (0.008, 1.0)
PINCH_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


def finger_spec(xml: str, vertex: int, position: FloatArray, marks: FloatArray | None = None) -> Any:
    """The cloth model's spec with the uncovering finger: a mocap body at ``position`` (the vertex's
    position in the model's initial configuration, so that the connect anchors coincide) and a
    ``connect`` equality to the cap vertex body ``cap_<vertex>``, off at first. The finger is the
    last mocap body and the equality the last equality. ``marks`` (world points, optional) become
    small visual sites (no collision, no mass), to show the eye region in pictures."""
    import mujoco

    try:
        spec = mujoco.MjSpec.from_string(xml)
    except ValueError as exc:
        raise KnitcapError(f"the cloth model does not parse: {str(exc).splitlines()[0]}") from None
    finger = spec.worldbody.add_body(name=FINGER_NAME, mocap=True, pos=np.asarray(position, float))
    finger.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.008, 0.0, 0.0],
        contype=0,
        conaffinity=0,
        rgba=[0.95, 0.75, 0.1, 1.0],
    )
    if marks is not None:
        for m in np.asarray(marks, float):
            spec.worldbody.add_site(
                type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.0016, 0.0, 0.0], pos=m, rgba=[0.1, 0.25, 0.95, 1.0]
            )
    eq = spec.add_equality()
    eq.name = FINGER_EQ_NAME
    eq.type = mujoco.mjtEq.mjEQ_CONNECT
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    eq.name1 = FINGER_NAME
    eq.name2 = f"cap_{int(vertex)}"
    eq.active = False
    eq.solref = list(PINCH_SOLREF)
    eq.solimp = list(PINCH_SOLIMP)
    return spec


def _state_spec() -> int:
    import mujoco

    s = mujoco.mjtState
    return int(s.mjSTATE_TIME | s.mjSTATE_QPOS | s.mjSTATE_QVEL | s.mjSTATE_ACT | s.mjSTATE_WARMSTART)


class FingerScene:
    """The variant model with the finger, its data, and the copy of a ClothSim's state into it
    (the sim's own state is left unchanged)."""

    def __init__(self, sim: Any, vertex: int, marks: FloatArray | None = None) -> None:
        import mujoco

        self.sim = sim
        spec = finger_spec(sim.layout.xml, vertex, sim.layout.cap_start[vertex], marks)
        try:
            self.model = spec.compile()
        except ValueError as exc:
            raise KnitcapError(f"the uncovering model does not compile: {str(exc).splitlines()[0]}") from None
        self.data = mujoco.MjData(self.model)
        m0, m = sim.model, self.model
        if (m.nq, m.nv, m.na) != (m0.nq, m0.nv, m0.na):
            raise KnitcapError("the uncovering model's degrees of freedom differ from the cloth model's")
        # the rollout's conditions: friction, stiffness (the finger's geom comes last)
        m.geom_friction[: m0.ngeom] = m0.geom_friction
        m.flex_friction[:] = m0.flex_friction
        m.flex_stiffness[:] = m0.flex_stiffness
        m.flex_bending[:] = m0.flex_bending
        m.eq_data[: m0.neq] = m0.eq_data
        self.finger = m.nmocap - 1
        self.eq = m.neq - 1
        st = _state_spec()
        state = np.empty(mujoco.mj_stateSize(m0, st))
        mujoco.mj_getState(m0, sim.data, state, st)
        mujoco.mj_setState(m, self.data, state, st)
        self.data.mocap_pos[: m0.nmocap] = sim.data.mocap_pos
        self.data.mocap_quat[: m0.nmocap] = sim.data.mocap_quat
        self.data.eq_active[: m0.neq] = sim.data.eq_active
        self.data.eq_active[self.eq] = 0
        m.opt.gravity[:] = m0.opt.gravity
        self.data.mocap_pos[self.finger] = self.data.flexvert_xpos[vertex]
        mujoco.mj_forward(m, self.data)
        self.vertex = vertex
        # rows of the finger's connect in efc_force: after the other active equalities' rows
        self._rows_before = 3 * int(np.sum(self.data.eq_active[: self.eq]))

    def finger_force(self) -> float:
        """The norm of the finger's pinch force (its connect's constraint force) now."""
        f = self.data.efc_force[self._rows_before : self._rows_before + 3]
        return float(np.linalg.norm(f))
