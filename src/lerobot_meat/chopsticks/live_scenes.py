"""The simulated scenes live in this process, by name: how a scripted leader finds the follower's scene.

`lerobot-record` and `lerobot-teleoperate` build the robot and the teleoperator from separate configs, in
one process. A simulated follower with `scene=<name>` registers its scene's episodes here on connect (and
removes them on disconnect); a scripted leader with `script=<name>` looks them up when first read
(`lerobot-teleoperate` connects the teleoperator before the robot) and plans each demonstration from the
follower's live state. Light: no simulator import.
"""

_LIVE: dict[str, object] = {}


def register(name: str, episodes: object) -> None:
    """Make `episodes` (a `ChopsticksEpisodes`) the live scene `name`; one follower per scene and process."""
    if name in _LIVE and _LIVE[name] is not episodes:
        raise RuntimeError(f"a simulated follower with scene {name!r} is already connected in this process")
    _LIVE[name] = episodes


def unregister(name: str, episodes: object) -> None:
    if _LIVE.get(name) is episodes:
        del _LIVE[name]


def get(name: str) -> object:
    """The live scene `name`.

    Raises:
        RuntimeError: no follower with that scene is connected in this process.
    """
    if name not in _LIVE:
        raise RuntimeError(
            f"the scripted leader `teleop.script={name}` drives the follower's live scene: it needs "
            f"`--robot.type=lite6_follower --robot.backend=mujoco --robot.scene={name}` connected in the "
            f"same process (as in `lerobot-record` and `lerobot-teleoperate`); live scenes: {sorted(_LIVE)}"
        )
    return _LIVE[name]
