"""The Chopsticks scene on the simulated Lite 6: layouts, both cameras, the scripted rollouts."""

import numpy as np
import pytest

from lerobot_meat.chopsticks.rollout import run_scripted
from lerobot_meat.chopsticks.scene import BOX_AREA, MIN_ROD_GAP, ChopsticksLayout, make_sim
from lerobot_meat.robots.lite6.mjcf import TABLE_HEIGHT


def test_layouts_are_random_inside_the_box_area_and_apart():
    layouts = [ChopsticksLayout.sample(seed) for seed in range(20)]
    assert ChopsticksLayout.sample(3) == layouts[3]  # a seed gives the same layout
    assert len({layout.centers for layout in layouts}) == 20
    (x0, x1), (y0, y1) = BOX_AREA
    for layout in layouts:
        for x, y in layout.centers:
            assert x0 <= x <= x1 and y0 <= y <= y1
        assert np.linalg.norm(np.subtract(*layout.centers)) >= MIN_ROD_GAP


def test_the_scene_builds_places_the_rods_at_rest_and_renders_both_cameras():
    sim, scene = make_sim({"side": (48, 64), "front": (48, 64)})
    scene.place(ChopsticksLayout.sample(1))
    for _ in range(400):  # 0.2 s: the rods stay where they were put
        sim.mujoco.mj_step(sim.model, sim.data)
    rods = scene.state().rod_ends
    assert np.abs(rods[:, :, 2] - (TABLE_HEIGHT + 0.005)).max() < 0.002
    centers = rods.mean(axis=1)[:, :2]
    assert centers == pytest.approx(np.asarray(ChopsticksLayout.sample(1).centers), abs=0.003)
    side, front = sim.render("side"), sim.render("front")
    assert side.shape == front.shape == (48, 64, 3)
    assert side.std() > 5 and np.abs(side.astype(int) - front).mean() > 5  # two different views
    sim.close()


@pytest.mark.host_line
@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3])
def test_the_scripted_leader_puts_both_rods_in_the_cup(seed):
    result = run_scripted(seed)
    assert result.stage == 6  # Table 4: both chopsticks located, lifted and put
    assert result.efforts == [1, 1]
