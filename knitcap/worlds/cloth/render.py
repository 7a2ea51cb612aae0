"""Pictures of the cloth world: frames of a rollout, written as a GIF or an MP4 clip.

Offscreen rendering needs an OpenGL backend: ``MUJOCO_GL=egl`` (Mesa's software EGL works on a
machine without a GPU). MP4 needs the ``imageio-ffmpeg`` package; GIF needs only Pillow.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.outcome import Outcome
from knitcap.policy.spline import Policy

UInt8Array = NDArray[np.uint8]
FORMATS = (".gif", ".mp4")

# MuJoCo picks its OpenGL back-end when it is first imported: default to EGL (headless) unless the
# user chose one.
os.environ.setdefault("MUJOCO_GL", "egl")


def check_video_path(path: str | os.PathLike[str]) -> None:
    """Refuse a clip name this module cannot write, before any simulation runs."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise KnitcapError(f"video file must end in {' or '.join(FORMATS)}, got {Path(path).name!r}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise KnitcapError("writing .mp4 needs the imageio-ffmpeg package; use a .gif file") from None


class FrameRecorder:
    """An observer for :meth:`knitcap.worlds.cloth.sim.ClothSim.run` that renders a frame every
    1 / ``fps`` simulated seconds from a camera orbiting the head (``azimuth`` degrees, 0 = from the
    right (+u), -90 = from behind)."""

    def __init__(
        self,
        model: Any,
        center: NDArray[np.float64],
        *,
        width: int = 400,
        height: int = 320,
        fps: float = 20.0,
        azimuth: float = -130.0,
        elevation: float = -12.0,
        distance: float = 0.62,
    ):
        import mujoco

        try:
            self.renderer = mujoco.Renderer(model, height, width)
        except Exception as exc:
            raise KnitcapError(
                f"offscreen rendering failed ({exc}); set MUJOCO_GL=egl and install libegl1"
            ) from None
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = center
        self.camera.distance = distance
        self.camera.azimuth = azimuth
        self.camera.elevation = elevation
        self.period = 1.0 / fps
        self.fps = fps
        self.frames: list[UInt8Array] = []
        self._next = 0.0
        self._offset = 0.0
        self._last_t = 0.0

    def __call__(self, phase: str, t: float, model: Any, data: Any) -> None:
        if t < self._last_t:  # a new phase clock (the pre-roll, then the rollout)
            self._offset += self._last_t
        self._last_t = t
        now = t + self._offset
        if now + 1e-9 >= self._next:
            self._next = now + self.period
            self.frame(data)

    def frame(self, data: Any) -> UInt8Array:
        """Render one frame now and keep it."""
        self.renderer.update_scene(data, self.camera)
        img = self.renderer.render().copy()
        self.frames.append(img)
        return img

    def close(self) -> None:
        self.renderer.close()


def write_clip(frames: list[UInt8Array], path: str | os.PathLike[str], fps: float) -> Path:
    """Write ``frames`` to ``path`` (.gif or .mp4) through a temporary file and a rename."""
    import imageio.v2 as imageio

    check_video_path(path)
    p = Path(path)
    suffix = p.suffix.lower()
    if not frames:
        raise KnitcapError("no frames to write")
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.stem}.tmp{suffix}")
    try:
        if suffix == ".gif":
            imageio.mimsave(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            imageio.mimsave(tmp, frames, fps=fps, macro_block_size=8)
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)
    return p


def record_rollout(
    world: Any,
    policy: Policy,
    path: str | os.PathLike[str],
    *,
    seed: int | None = None,
    fps: float = 20.0,
    width: int = 400,
    height: int = 320,
    preroll: bool = False,
) -> Outcome:
    """Roll ``policy`` out in a :class:`~knitcap.worlds.cloth.world.ClothWorld` while filming it,
    write the clip to ``path`` (.gif or .mp4) and return the outcome (the same as without filming).
    With ``preroll`` the clip starts with the pre-roll that hooks the rim under the occiput."""
    check_video_path(path)
    if not isinstance(policy, Policy):
        policy = Policy(np.asarray(policy, float))
    sim, traj, cond = world.prepare(policy, seed)
    center = sim.ellipsoid.center - 0.03 * sim.ellipsoid.w
    rec = FrameRecorder(sim.model, center, width=width, height=height, fps=fps)
    try:
        if preroll:
            sim.start_state = sim._preroll(observer=rec)
        res_outcome = world.run(sim, traj, policy.phi_mean(), cond, seed, observer=rec)
        rec.frame(sim.data)
        write_clip(rec.frames, path, fps)
    finally:
        rec.close()
    return res_outcome
