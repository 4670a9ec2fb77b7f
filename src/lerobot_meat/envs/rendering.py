"""MuJoCo frames rendered fast on a CPU, for envs whose model's rendering defaults are slow there.

A model's defaults (a large offscreen buffer, multisampling, shadows, reflections) cost the same whatever the
frame size; this renders into a buffer of the frame's size, without multisampling and, unless asked, without
shadows or reflections. One renderer per frame size (MuJoCo's renderer has one size).
"""

from __future__ import annotations

import mujoco
import numpy as np


class OffscreenRenderer:
    """(H, W, 3) uint8 frames of a MuJoCo model's cameras, at one size."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, shadows: bool = False):
        # The offscreen buffer is allocated with the context: size it to the frames before creating it.
        model.vis.global_.offwidth = max(width, 1)
        model.vis.global_.offheight = max(height, 1)
        model.vis.quality.offsamples = 0
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = shadows

    def render(self, data: mujoco.MjData, camera: str | mujoco.MjvCamera) -> np.ndarray:
        """The frame of `camera`: a camera of the model by name, or a free camera."""
        self.renderer.update_scene(data, camera=camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()
