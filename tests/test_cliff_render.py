"""The cliff's ``rgb_array`` render: ``pixels`` shows the agent in the cell of ``position``, and only on request."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_lp.envs import SlipCliffEnv


def test_pixels_mark_the_agents_cell_on_every_step():
    env = SlipCliffEnv(batch_size=[16], seed=0, render_mode="rgb_array")
    check_env_specs(env)
    rollout = env.rollout(30, break_when_any_done=False)
    pixels, positions = rollout["next", "pixels"].flatten(0, 1), rollout["next", "position"].flatten(0, 1)
    agent = (pixels == torch.tensor(SlipCliffEnv.AGENT_COLOR, dtype=torch.uint8)).all(-1)  # [N, H, W]
    size = SlipCliffEnv.CELL_PIXELS
    for marked, (row, col) in zip(agent, positions.tolist()):
        rows, cols = marked.nonzero(as_tuple=True)
        assert len(rows) > 0, "the agent is drawn"
        assert set((rows // size).tolist()) == {row} and set((cols // size).tolist()) == {col}


def test_no_pixels_by_default_and_a_bad_render_mode_is_named():
    assert "pixels" not in SlipCliffEnv(batch_size=[2]).reset().keys()
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array', got 'human'"):
        SlipCliffEnv(render_mode="human")
