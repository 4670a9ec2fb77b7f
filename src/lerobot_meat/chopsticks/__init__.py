"""The paper's Chopsticks task on the simulated Lite 6 (section 6, Table 4, Fig. 12).

The task, not the device:
- `scene`: two rods and a cup composed onto the arm model, a layout per seed;
- `script`: the scripted demonstrator's waypoints and joint trajectory;
- `stages`: Table 4's stages and Fig. 12's efforts from the simulator state;
- `episodes`: a follower's scene over a recording, a layout per episode, each scored and logged as a trial;
- `leader`: the demonstrator as a scripted leader arm; `live_scenes`: how it finds its follower's scene;
- `rollout`: `lerobot-meat-chopsticks`, the demonstrator scored without LeRobot's loop.

`robots/lite6` is the arm; a simulated follower with `scene=chopsticks` imports this room when it connects.
"""
