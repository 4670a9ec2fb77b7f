"""The lab's gym entry point, and the eval-video frame as an observation for envs that observe no camera.

LeRobot 0.7's `lerobot-eval` takes its videos from the first RGB image of each observation (it never calls
`render()`), so an env that observes state only fails there ("This environment exposes no RGB
observation"). With `frame_in_observation=True` (which the lab's env configs set for LeRobot 0.7 only, see
`LabEnvConfig.sim_settings`) such an env also observes its `render()` frame, at the visualization size, as
`pixels/video_frame`; a policy that was trained without that camera never reads it.
"""

from importlib import import_module
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

VIDEO_FRAME = "video_frame"


class FrameInObservation(gym.ObservationWrapper):
    """Adds the env's `render()` frame (H, W, 3) uint8 as `pixels/video_frame` to each observation."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.unwrapped
        shape = (base.visualization_height, base.visualization_width, 3)
        observed = dict(env.observation_space.spaces)
        observed["pixels"] = spaces.Dict({VIDEO_FRAME: spaces.Box(0, 255, shape, dtype=np.uint8)})
        self.observation_space = spaces.Dict(observed)

    def observation(self, observation: dict) -> dict:
        return {**observation, "pixels": {VIDEO_FRAME: self.env.render()}}


def make_lab_env(simulator: str, frame_in_observation: bool = False, **kwargs: Any) -> gym.Env:
    """The env `simulator` ("module:Class", imported now) names, built with `kwargs`; with
    `frame_in_observation`, an env that observes no camera also observes its eval-video frame."""
    module_name, class_name = simulator.split(":")
    env = getattr(import_module(module_name), class_name)(**kwargs)
    observes_pixels = "pixels" in getattr(env.observation_space, "spaces", {})
    return FrameInObservation(env) if frame_in_observation and not observes_pixels else env
