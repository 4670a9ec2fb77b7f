"""How much of a 20 Hz control tick MEAT's `select_action` takes on the simulated Lite 6, on this machine.

The loop is `lerobot-record --policy.path`'s: observe, `predict_action` (preprocess, `select_action`,
postprocess), `send_action`, sleep to the tick. With temporal ensembling (the paper's deployment) the model
runs on every tick; without it, once per `n_action_steps` ticks and the others pop a queued action.

    MUJOCO_GL=egl .venv/bin/python benchmarks/lite6_control_loop.py --seconds=10 --image_height=96 \
        --image_width=128
    MUJOCO_GL=egl .venv/bin/python benchmarks/lite6_control_loop.py --policy.paper_dims=true \
        --image_height=480 --image_width=640 --seconds=5
"""

import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

try:  # LeRobot 0.6 moved them
    from lerobot.common.control_utils import predict_action
    from lerobot.utils.feature_utils import build_dataset_frame, combine_feature_dicts, hw_to_dataset_features
except ImportError:  # LeRobot 0.4
    from lerobot.datasets.utils import build_dataset_frame, combine_feature_dicts, hw_to_dataset_features
    from lerobot.utils.control_utils import predict_action
from lerobot.policies.utils import make_robot_action
from lerobot.utils.robot_utils import precise_sleep
from tqdm import tqdm

from lerobot_meat import MEATConfig, MEATPolicy, make_meat_pre_post_processors
from lerobot_meat.command_line import Command
from lerobot_meat.robots.lite6.arm import HOME
from lerobot_meat.robots.lite6.camera_config import Lite6SimCameraConfig
from lerobot_meat.robots.lite6_follower.config_lite6_follower import Lite6FollowerConfig
from lerobot_meat.robots.lite6_follower.lite6_follower import Lite6Follower

SMALL_DIMS = dict(
    dim_model=128,
    n_heads=4,
    dim_feedforward=256,
    n_encoder_layers=2,
    n_decoder_layers=2,
    n_vae_encoder_layers=2,
)


@dataclass
class ControlLoopTiming:
    """Per-tick timings of one run (milliseconds) and the share of ticks that fit the tick budget."""

    fps: int
    ticks: int
    model_parameters: int
    image_size: tuple[int, int]
    temporal_ensembling: bool
    policy_ms_p50: float
    policy_ms_p95: float
    policy_ms_max: float
    share_policy_within_tick: float  # share of ticks whose predict_action took <= 1000 / fps ms
    share_ticks_on_time: float  # share of whole ticks (observe + predict + send) within 1000 / fps ms


def build_policy(image_size: tuple[int, int], paper_dims: bool, temporal_ensembling: bool, device: str):
    """A randomly initialised MEAT for the follower's 7-d state, 2 cameras and 7-d action, with processors."""
    height, width = image_size
    images = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, height, width))
        for c in ("side", "front")
    }
    dims = {} if paper_dims else SMALL_DIMS  # MEATConfig's defaults are the paper's Table 11 dims
    steps = dict(temporal_ensemble_coeff=0.01, n_action_steps=1) if temporal_ensembling else {}
    config = MEATConfig(
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (7,)), **images},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        pretrained_backbone_weights=None,
        device=device,
        **dims,
        **steps,
    )
    policy = MEATPolicy(config).to(device).eval()
    # Untrained weights: actions de-normalised around home with a small spread stay within the arm's limits.
    around_home = {"mean": torch.tensor([*HOME, 0.0]), "std": torch.full((7,), 0.05)}
    image_unit = {"mean": torch.zeros(3, 1, 1), "std": torch.ones(3, 1, 1)}
    stats = {"observation.state": around_home, "action": around_home, **dict.fromkeys(images, image_unit)}
    preprocessor, postprocessor = make_meat_pre_post_processors(config, dataset_stats=stats)
    return policy, preprocessor, postprocessor


def measure(
    seconds: float = 10.0,
    fps: int = 20,
    image_size: tuple[int, int] = (96, 128),
    paper_dims: bool = False,
    temporal_ensembling: bool = True,
    device: str = "cpu",
) -> ControlLoopTiming:
    """Run MEAT on the simulated follower for `seconds` and time every tick."""
    height, width = image_size
    camera = Lite6SimCameraConfig(width=width, height=height, fps=fps)
    robot = Lite6Follower(Lite6FollowerConfig(backend="mujoco", cameras={"side": camera, "front": camera}))
    policy, preprocessor, postprocessor = build_policy(image_size, paper_dims, temporal_ensembling, device)
    features = combine_feature_dicts(
        hw_to_dataset_features(robot.action_features, "action"),
        hw_to_dataset_features(robot.observation_features, "observation"),
    )
    budget = 1.0 / fps
    policy_s, tick_s = [], []
    robot.connect()
    try:
        policy.reset()
        for _ in tqdm(range(int(seconds * fps)), desc="control ticks", leave=False):
            start = time.perf_counter()
            observation = robot.get_observation()
            frame = build_dataset_frame(features, observation, prefix="observation")
            before = time.perf_counter()
            values = predict_action(
                frame, policy, torch.device(device), preprocessor, postprocessor, False, "move", robot.name
            )
            policy_s.append(time.perf_counter() - before)
            robot.send_action(make_robot_action(values, features))
            tick_s.append(time.perf_counter() - start)
            precise_sleep(max(budget - tick_s[-1], 0.0))
    finally:
        robot.disconnect()
    policy_ms = np.asarray(policy_s[1:]) * 1e3  # the first call builds caches: not a steady tick
    return ControlLoopTiming(
        fps=fps,
        ticks=len(policy_ms),
        model_parameters=sum(p.numel() for p in policy.parameters()),
        image_size=image_size,
        temporal_ensembling=temporal_ensembling,
        policy_ms_p50=float(np.percentile(policy_ms, 50)),
        policy_ms_p95=float(np.percentile(policy_ms, 95)),
        policy_ms_max=float(policy_ms.max()),
        share_policy_within_tick=float((policy_ms <= budget * 1e3).mean()),
        share_ticks_on_time=float((np.asarray(tick_s[1:]) <= budget).mean()),
    )


@dataclass
class RandomMEATConfig:
    """`--policy.*`: the randomly initialised MEAT that the loop runs."""

    device: str = "cpu"  # where the policy runs
    paper_dims: bool = False  # the paper's Table 11 model, not a small one
    temporal_ensembling: bool = True  # false: the model runs once per chunk, the ticks between pop actions


@dataclass
class ControlLoopConfig:
    seconds: float = 10.0  # how long the loop runs
    fps: int = 20  # control ticks per second
    image_height: int = 96  # of both cameras
    image_width: int = 128  # of both cameras
    policy: RandomMEATConfig = field(default_factory=RandomMEATConfig)

    def __post_init__(self) -> None:
        # The first tick builds caches and is left out of the figures: at least one more must be timed.
        if self.fps < 1 or int(self.seconds * self.fps) < 2:
            raise ValueError(f"--seconds x --fps must be 2 ticks or more, got {self.seconds} s at {self.fps}")
        if self.image_height < 1 or self.image_width < 1:
            size = f"{self.image_height}x{self.image_width}"
            raise ValueError(f"--image_height and --image_width must be >= 1, got {size}")


def time_control_loop(config: ControlLoopConfig) -> None:
    policy = config.policy
    timing = measure(
        config.seconds,
        config.fps,
        (config.image_height, config.image_width),
        policy.paper_dims,
        policy.temporal_ensembling,
        policy.device,
    )
    for key, value in asdict(timing).items():
        print(f"{key}: {value}")


COMMAND = Command(
    prog="benchmarks/lite6_control_loop.py",
    config_class=ControlLoopConfig,
    run=time_control_loop,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
