"""The observation spec: what a policy sees of a task (cameras, image size, object poses, render options).

One dataclass, used by the env configs (`--env.*`), the scripted recorder (`--cameras`, `--image_height`...)
and experiment plans (`observation:`), so a dataset is recorded with exactly what its env will render at
evaluation. Like `tasks`, this module imports no simulator.
"""

from dataclasses import dataclass, field

from lerobot_meat.tasks import TaskSpec

STATE_KEY = "observation.state"
ENV_STATE_KEY = "observation.environment_state"
IMAGE_KEY_PREFIX = "observation.images."


@dataclass
class ObservationSpec:
    """What is observed of a task.

    Attributes:
        cameras: Cameras to render (a subset of the task's); empty means state only, and then
            `environment_state` must be True so that the policy still sees the objects.
        image_height / image_width: Rendered image size in pixels.
        environment_state: Also observe the object poses (`observation.environment_state`).
        shadows: Render shadows (frames then equal the simulator's defaults); False is much cheaper on CPU.
    """

    cameras: list[str] = field(default_factory=lambda: ["top"])
    image_height: int = 480
    image_width: int = 640
    environment_state: bool = False
    shadows: bool = True

    def __post_init__(self):
        self.cameras = list(self.cameras)

    def validate(self, task: TaskSpec, prefix: str = "", names: dict[str, str] | None = None) -> None:
        """Raise a ValueError naming the field when this spec does not fit `task`.

        Args:
            prefix: How the caller spells the fields, e.g. "env." or "observation.", for the messages.
            names: The caller's own names of fields, e.g. {"image_height": "observation_height"} or
                {"cameras": "--cameras"} for a command line.
        """

        def name(field_name: str) -> str:
            return f"`{prefix}{(names or {}).get(field_name, field_name)}`"

        unknown = [camera for camera in self.cameras if camera not in task.cameras]
        if unknown:
            raise ValueError(f"{name('cameras')} entries must be in {list(task.cameras)}, unknown: {unknown}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"{name('cameras')} lists a camera twice: {self.cameras}")
        if not self.cameras and not self.environment_state:
            raise ValueError(
                f"{name('cameras')} is empty and {name('environment_state')} is false: "
                "nothing would show the objects"
            )
        for field_name in ("image_height", "image_width"):
            value = getattr(self, field_name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name(field_name)} must be an integer >= 1, got {value!r}")

    def image_shape(self) -> tuple[int, int, int]:
        """(H, W, 3), the layout of a rendered frame."""
        return (self.image_height, self.image_width, 3)

    def dataset_features(self, task: TaskSpec) -> dict[str, dict]:
        """LeRobotDataset feature entries of the observation (state, cameras, object poses)."""
        features: dict[str, dict] = {
            STATE_KEY: {"dtype": "float32", "shape": (task.state_size,), "names": None},
        }
        for camera in self.cameras:
            features[IMAGE_KEY_PREFIX + camera] = {
                "dtype": "image",
                "shape": self.image_shape(),
                "names": ["height", "width", "channels"],
            }
        if self.environment_state:
            features[ENV_STATE_KEY] = {"dtype": "float32", "shape": (task.env_state_size,), "names": None}
        return features
