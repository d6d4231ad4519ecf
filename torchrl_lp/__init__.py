"""torchrl-lp: Loop Penalty (LP) for optimising success rate with TorchRL.

Subpackages, one concept each:

- :mod:`torchrl_lp.transforms`: the loop mask (functional core, similarity metrics, the TorchRL transform) and the
  binary success reward.
- :mod:`torchrl_lp.envs`: the slip cliff-walk, ViZDoom two-route navigation and PyBullet Jaco2 grasping envs.
- :mod:`torchrl_lp.analysis`: exact oracles (optimal success rate, policy evaluation) and uniformity analysis.
- :mod:`torchrl_lp.objectives`: the LP loss modules (QL-LP, MC-LP, PPO-LP).
- :mod:`torchrl_lp.evaluation`: success-rate evaluation with confidence intervals.
- :mod:`torchrl_lp.training`: readable training loops used by the hydra recipes.

TorchRL 0.14.1 and 0.15.x are supported (what differs between them: ``torchrl_lp._torchrl_compat``); importing the
package with another TorchRL fails at once, naming the installed version and the supported range.
"""

from torchrl_lp._torchrl_compat import TORCHRL_VERSION, check_torchrl_version

__version__ = "0.1.0"

check_torchrl_version(TORCHRL_VERSION)
