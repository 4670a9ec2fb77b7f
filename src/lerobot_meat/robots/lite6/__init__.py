"""What the Lite 6 follower and leader share: the arm's joints and limits, the safety checks, the two backends
(`xarm`: the real arm through xarm-python-sdk; `mujoco`: a simulated arm), the simulated arm's model and
cameras. Tasks built on it (the Chopsticks scene) live in rooms of their own (`lerobot_meat.chopsticks`).

Only `arm` and `safety` are light; the backend modules import their SDK or MuJoCo and are imported when a
device connects.
"""
