"""What differs between the supported TorchRL releases, 0.14.1 and 0.15.x (each with its own tensordict), in one place.

- The range itself: ``import torchrl_lp`` refuses a TorchRL outside :data:`SUPPORTED_TORCHRL`, naming the installed
  version (:func:`check_torchrl_version`), before anything imports TorchRL: this module imports it only inside
  functions.
- Weight sync of the local worker collector: TorchRL 0.15's ``SharedMemWeightSyncScheme`` takes ``atomic`` and warns
  (FutureWarning) when it is left out, its default changing in 0.16; 0.14's has no such argument
  (:func:`worker_weight_sync_schemes`).

The rest of what the library uses is the same in both, checked on the installed one by the tests: the collector
classes and the arguments the library passes them, the losses' keys and the private hooks the LP losses override
(tests/test_objectives.py), the logger API. Checked by hand on the cliff (QL-LP, MC-LP, PPO-LP; 0.14.1 and 0.15.0):
a seeded run gives the same results under either, and either's checkpoint evaluates under the other.

Examples:
    >>> check_torchrl_version("0.15.0")
    >>> check_torchrl_version("0.13.3")
    Traceback (most recent call last):
        ...
    ImportError: torchrl-lp needs TorchRL >=0.14.1,<0.16 (0.14.1 or 0.15.x), but TorchRL 0.13.3 is installed: ...
"""

from __future__ import annotations

import importlib.metadata

from packaging.specifiers import SpecifierSet
from packaging.version import Version

#: The TorchRL releases this library runs on; pyproject.toml's requirement (tests/test_torchrl_compat.py).
SUPPORTED_TORCHRL = ">=0.14.1,<0.16"
#: The installed TorchRL's version, read from its package metadata (TorchRL itself is not imported for it).
TORCHRL_VERSION = importlib.metadata.version("torchrl")
UNSUPPORTED_TORCHRL_ERR = (
    "torchrl-lp needs TorchRL {supported} (0.14.1 or 0.15.x), but TorchRL {installed} is installed: "
    "pip install 'torchrl{supported}' (pip picks the tensordict that goes with it)."
)
#: The first release whose ``SharedMemWeightSyncScheme`` takes ``atomic``.
ATOMIC_WEIGHT_SYNC_SINCE = Version("0.15")


def check_torchrl_version(installed: str) -> None:
    """Raises ImportError naming ``installed`` and :data:`SUPPORTED_TORCHRL` unless ``installed`` lies in that range.

    Pre-releases and local builds of a supported release pass (``0.15.1rc1``, ``0.14.1+cpu``); those of 0.16 do not.

    Args:
        installed: a TorchRL version string, e.g. :data:`TORCHRL_VERSION`.
    """
    if not SpecifierSet(SUPPORTED_TORCHRL).contains(installed, prereleases=True):
        raise ImportError(UNSUPPORTED_TORCHRL_ERR.format(supported=SUPPORTED_TORCHRL, installed=installed))


def worker_weight_sync_schemes(policy) -> dict | None:
    """``weight_sync_schemes`` for a :class:`~torchrl.collectors.MultiSyncCollector`: TorchRL's default shared-memory
    scheme, with the workers reading the policy's weights in place under both releases.

    That is 0.14's only behaviour and 0.15's default, which 0.15 asks to choose explicitly (``atomic``) since 0.16 will
    make workers keep private copies. In place is exact here: the workers wait between batches while the learner
    updates (the collector sends them one "continue" per batch), and the loop sends the weights after every update.

    Args:
        policy: the collector's policy; one that is no ``nn.Module`` has no weights to sync: None, as TorchRL's default.

    Examples:
        >>> from torch import nn
        >>> worker_weight_sync_schemes(nn.Linear(2, 2))["policy"]  # doctest: +ELLIPSIS
        <torchrl.weight_update...SharedMemWeightSyncScheme object at ...>
        >>> worker_weight_sync_schemes(lambda td: td) is None
        True
    """
    import torch
    from torchrl.weight_update import SharedMemWeightSyncScheme

    if not isinstance(policy, torch.nn.Module):
        return None
    in_place = {"atomic": False} if Version(TORCHRL_VERSION) >= ATOMIC_WEIGHT_SYNC_SINCE else {}
    return {"policy": SharedMemWeightSyncScheme(**in_place)}
