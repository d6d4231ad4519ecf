"""The documentation figure of the grasping env: what the policy sees along the risky route, and the layout from the
side.

``python -m torchrl_lp.plotting.grasp docs/grasp_observation.png`` writes it (the only file it writes).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the non-interactive backend)
import numpy as np  # noqa: E402

from torchrl_lp.envs.grasp.env import ACTION_NAMES, GRASP_ACTION, JacoGraspEnv  # noqa: E402
from torchrl_lp.envs.grasp.scene import CameraSpec  # noqa: E402

SIDE_CAMERA = CameraSpec(eye=(0.35, -1.25, 0.55), target=(0.4, 0.0, 0.1), fov_deg=45.0)


def observation_figure(path: str | Path) -> Path:
    """Save four 64x64 policy observations along the risky route and a side view of the layout at ``path``.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     observation_figure(Path(tmp) / "grasp.png").stat().st_size > 10_000
        True
    """
    across = ACTION_NAMES.index("+y")
    actions = [across] * 4 + [GRASP_ACTION]
    captions = {0: "start", 2: "in the gap (noisy area)", 4: "above the cube", 5: "grasped and lifted: success"}
    env = JacoGraspEnv(p_noise=0.0)
    side = JacoGraspEnv(p_noise=0.0, width=320, height=240, camera=SIDE_CAMERA)
    frames = []
    try:
        obs, _ = env.reset(seed=0)
        frames.append((captions[0], obs["pixels"]))
        for index, action in enumerate(actions, start=1):
            obs, *_ = env.step(action)
            if index in captions:
                frames.append((captions[index], obs["pixels"]))
        side.reset(seed=0)
        for _ in range(2):
            side_obs, *_ = side.step(across)
    finally:
        env.close()
        side.close()
    figure, axes = plt.subplots(
        1,
        len(frames) + 1,
        figsize=(3.0 * len(frames) + 4.0, 3.2),
        gridspec_kw={"width_ratios": [1] * len(frames) + [1.33]},
    )
    for axis, (caption, image) in zip(axes, frames):
        axis.imshow(image, interpolation="nearest")
        axis.set_title(caption, fontsize=9)
        axis.axis("off")
    axes[-1].imshow(np.asarray(side_obs["pixels"]))
    axes[-1].set_title("side view (not an observation): hand in the gap", fontsize=9)
    axes[-1].axis("off")
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", type=Path)
    observation_figure(parser.parse_args().path)


if __name__ == "__main__":
    main()
