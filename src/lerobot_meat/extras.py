"""The optional extras of `lerobot_policy_meat`, and one clear error when a command needs a missing one."""

# extra -> what it provides
EXTRAS = {
    "aloha": "the ALOHA simulation (the aloha_fast env, scripted demonstrations)",
    "async": "serving a policy to a robot from another process (LeRobot's async inference)",
    "kitchen": "the Franka Kitchen simulation and Minari datasets (the franka_kitchen env, its converter)",
    "metaworld": "MetaWorld's tasks (the mw_state env, scripted MetaWorld demonstrations)",
    "robomimic": "the RoboMimic tasks on robosuite (the robomimic env, re-rendering robomimic datasets)",
    "lite6": "the real UFactory Lite 6 arm (xarm-python-sdk)",
    "peft": "LoRA and the other adapters of lerobot-train --peft.*",
    "ray": "the Ray executor of lerobot-meat-experiment (--executor.type=ray)",
}


def missing_extra(extra: str, error: ImportError) -> ImportError:
    """An ImportError that names what failed to import and the extra that installs it.

    Used as `except ImportError as error: raise missing_extra("aloha", error) from error` around a module's
    optional imports.
    """
    return ImportError(
        f"{EXTRAS[extra]} needs {error.name or 'a module'!r}, which does not import here ({error}). Install "
        f'the `{extra}` extra: pip install -e ".[{extra}]" in a checkout, or pip install '
        f'"lerobot_policy_meat[{extra}]" (on Python 3.13 see the README\'s install section).'
    )
