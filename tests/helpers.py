"""Small real artifacts the tests share: a tiny LeRobotDataset on disk, tiny MEAT configs, and the LeRobot
commands that train one on a recording and deploy it on a robot."""

import dataclasses
import sys
from collections.abc import Callable
from importlib.metadata import version
from importlib.util import find_spec
from pathlib import Path

import numpy as np
from lerobot.configs.default import EvalConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_meat import MEATConfig
from lerobot_meat.bench.settings import QUICK_TRANSFORMER_DIMS
from lerobot_meat.compat import tracking_off_flags

STATE_DIM = 14
IMAGE_SHAPE = (24, 32, 3)  # (H, W, C) as LeRobot stores images
TINY_DIMS = dict(
    **QUICK_TRANSFORMER_DIMS,  # the benchmark's --quick dims: one definition of "tiny"
    chunk_size=10,
    n_action_steps=10,
    vision_backbone="resnet18",
    pretrained_backbone_weights=None,
)
# The same values as lerobot-train flags.
TINY_POLICY_FLAGS = [
    f"--policy.{key}={'null' if value is None else value}" for key, value in TINY_DIMS.items()
]


def eval_step_cap_flags(steps: int) -> list[str]:
    """The `lerobot-eval` flags that cap each episode at `steps` where the installed LeRobot can: 0.7's
    `--eval.max_episode_steps` (meant for quick end-to-end checks); none on 0.4, whose env runs its own
    length."""
    fields = {field.name for field in dataclasses.fields(EvalConfig)}
    return [f"--eval.max_episode_steps={steps}"] if "max_episode_steps" in fields else []


def write_tiny_dataset(
    root: Path,
    n_episodes: int = 2,
    episode_length: int = 20,
    seed: int = 0,
    phases: list[str] | None = None,
    gripper: Callable[[int, int], float] | None = None,
) -> Path:
    """A real LeRobotDataset (images in parquet, no video) with one top camera and 14-d state/action.

    With `phases`, frames also get a `phase_index` column (names = `phases`) that walks through them in order.
    With `gripper`, the state's last entry is named `gripper.pos` and is `gripper(episode, frame)`.
    """
    rng = np.random.default_rng(seed)
    features = {
        "observation.images.top": {
            "dtype": "image",
            "shape": IMAGE_SHAPE,
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
        "action": {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
    }
    if gripper:
        names = [f"joint{i}.pos" for i in range(1, STATE_DIM)] + ["gripper.pos"]
        features["observation.state"]["names"] = names
    if phases:
        features["phase_index"] = {"dtype": "int64", "shape": (1,), "names": list(phases)}
    dataset = LeRobotDataset.create(
        repo_id="local/tiny", fps=50, features=features, root=root, use_videos=False
    )
    for episode in range(n_episodes):
        for t in range(episode_length):
            frame = {
                "observation.images.top": rng.integers(0, 256, IMAGE_SHAPE, dtype=np.uint8),
                "observation.state": rng.standard_normal(STATE_DIM).astype(np.float32),
                "action": rng.standard_normal(STATE_DIM).astype(np.float32),
                "task": "transfer the cube",
            }
            if phases:
                frame["phase_index"] = np.array([t * len(phases) // episode_length])
            if gripper:
                frame["observation.state"][-1] = gripper(episode, t)
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return root


def tiny_config(**overrides) -> MEATConfig:
    """A tiny MEAT config with one camera and 14-d state, for in-process tests."""
    values = {**TINY_DIMS, **overrides}
    return MEATConfig(
        input_features={
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, IMAGE_SHAPE[0], IMAGE_SHAPE[1])),
            "observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (STATE_DIM,))},
        device="cpu",
        **values,
    )


def save_policy_checkpoint(policy, dataset_root: Path, out: Path, repo_id: str = "local/tiny") -> Path:
    """`out` laid out as lerobot-train saves `pretrained_model`: weights, config and the processors built
    from the dataset's statistics by LeRobot's factory (any policy type)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_pre_post_processors

    policy.save_pretrained(out)
    stats = LeRobotDatasetMetadata(repo_id, root=dataset_root).stats
    for processor in make_pre_post_processors(policy.config, dataset_stats=stats):
        processor.save_pretrained(out)
    return out


# LeRobot 0.5 moved running a policy on a robot from `lerobot-record --policy.path` to `lerobot-rollout`,
# whose episodic strategy records the same dataset, episode by episode.
LEROBOT_DEPLOYS_WITH_ROLLOUT = tuple(int(part) for part in version("lerobot").split(".")[:2]) >= (0, 5)
# Each command wants its datasets' names to say what they are.
DEPLOYMENT_PREFIX = "rollout_" if LEROBOT_DEPLOYS_WITH_ROLLOUT else "eval_"
# LeRobot 0.7's lerobot-rollout picks its inference engine (`--inference.type`): inline (`sync`), chunk
# inference in a background thread (`rtc` with RTC disabled, which ACT-style policies can use), or chunks from
# `lerobot-policy-server` (`remote`, its flags given by the caller). None: the command has no choice (0.4).
INFERENCE_FLAGS = {
    "sync": ["--inference.type=sync"],
    # LeRobot's opt-in compile of predict_action_chunk; dynamo's graph capture (where a host read would break
    # the graph) without inductor's code generation, which costs minutes on this CPU.
    "sync_compiled": ["--inference.type=sync", "--use_torch_compile=true", "--torch_compile_backend=eager"],
    "background_chunks": ["--inference.type=rtc", "--inference.rtc.enabled=false"],
    "remote": ["--inference.type=remote"],
}
DEPLOYMENT_INFERENCE = (
    tuple(INFERENCE_FLAGS) if find_spec("lerobot.inference") and find_spec("zenoh") else (None,)
)


def env_observation(observation: dict, env_cfg, raw_key: str):
    """One entry of a vector env's observation as LeRobot's `make_env` returns it: under the gym env's own key
    on LeRobot 0.4, under the policy key the config's `features_map` gives it on 0.7."""
    return observation[raw_key] if raw_key in observation else observation[env_cfg.features_map[raw_key]]


def train_command(dataset_root: Path, repo_id: str, out: Path, policy: list[str] | None = None) -> list[str]:
    """`lerobot-train` for two steps on a recorded dataset (checkpoint under `out`): a tiny MEAT, or the
    policy that `policy`'s flags name (`--policy.path=...`)."""
    return [
        str(Path(sys.executable).parent / "lerobot-train"),
        *(policy or ["--policy.type=meat", *TINY_POLICY_FLAGS]),
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={dataset_root}",
        "--dataset.video_backend=pyav",
        f"--output_dir={out}",
        "--steps=2",
        "--save_freq=2",
        "--batch_size=2",
        "--num_workers=0",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        *tracking_off_flags(),
    ]


def deploy_command(
    robot_flags: list[str],
    checkpoint: Path | None,
    dataset_flags: list[str],
    fps: int,
    inference: str | None = DEPLOYMENT_INFERENCE[0],
    inference_flags: list[str] | None = None,
) -> list[str]:
    """The installed LeRobot's command that drives the robot with the checkpoint and records the episodes
    (`dataset_flags` name a repo id whose name starts with DEPLOYMENT_PREFIX), with the `inference` engine
    of `INFERENCE_FLAGS` (and `inference_flags`) where the command has a choice. A remote engine's server
    holds the policy: then `checkpoint` is None."""
    bin_dir = Path(sys.executable).parent
    if LEROBOT_DEPLOYS_WITH_ROLLOUT:
        command = [str(bin_dir / "lerobot-rollout"), "--strategy.type=episodic", f"--fps={fps}"]
        command += [*(INFERENCE_FLAGS[inference] if inference else []), *(inference_flags or [])]
    else:
        command = [str(bin_dir / "lerobot-record")]
    policy = [f"--policy.path={checkpoint}"] if checkpoint is not None else []
    return [*command, *robot_flags, *policy, *dataset_flags]


class GraphRecorder:
    """A torch.compile backend that runs each captured FX graph as is (like backend="eager") and keeps it."""

    def __init__(self):
        self.graphs: list = []

    def __call__(self, graph_module, example_inputs):
        self.graphs.append(graph_module)
        return graph_module.forward

    def host_reads(self) -> list[str]:
        """Nodes of any graph that copy a device value to the host (`.item()`, `.tolist()`, scalar reads)."""
        reads = []
        for graph_module in self.graphs:
            for node in graph_module.graph.nodes:
                name = str(node.target)
                if name in ("item", "tolist") or "_local_scalar_dense" in name:
                    reads.append(name)
        return reads


def process_alive(pid: int) -> bool:
    """The process exists and is not a zombie (Linux: read from /proc)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
