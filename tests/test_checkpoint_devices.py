"""A checkpoint saved on a GPU loads on a machine without one: its tensors land on the CPU (``weights_only=True`` kept).

Without a GPU here, the file is written by a process that tags the CPU storages it saves as ``cuda:0`` (a serialisation
location tagger, ``torch.serialization.register_package``): the bytes are those of a checkpoint saved on ``cuda:0``
(``save_checkpoint`` is ``torch.save`` into a temporary file; the writer skips the package import to start fast).
"""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_lp.training.checkpoint import (
    load_checkpoint,
    load_resumable_checkpoint,
    previous_checkpoint,
    save_checkpoint,
)

ROOT = Path(__file__).resolve().parents[1]
SAVE_AS_CUDA = """
import sys, torch
torch.serialization.register_package(
    0, lambda storage: "cuda:0" if storage.device.type == "cpu" else None, lambda storage, location: None
)
torch.save({"learner": {"weight": torch.arange(6.0).view(2, 3)}, "iteration": 7}, sys.argv[1])
"""


def saved_on_cuda(path: Path) -> Path:
    result = subprocess.run([sys.executable, "-c", SAVE_AS_CUDA, str(path)], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    return path


def test_a_checkpoint_saved_on_cuda_loads_on_the_cpu(tmp_path):
    path = saved_on_cuda(tmp_path / "checkpoint.pt")
    if not torch.cuda.is_available():  # the file really asks for CUDA: plain torch.load cannot place it here
        with pytest.raises(RuntimeError, match="CUDA"):
            torch.load(path, weights_only=True)
    for loaded in (load_checkpoint(path), load_resumable_checkpoint(path)):
        assert loaded["iteration"] == 7 and loaded["learner"]["weight"].device == torch.device("cpu")
        assert torch.equal(loaded["learner"]["weight"], torch.arange(6.0).view(2, 3))
    module = torch.nn.Linear(3, 2, bias=False)
    module.load_state_dict(load_checkpoint(path)["learner"])
    assert torch.equal(module.weight.detach(), torch.arange(6.0).view(2, 3))


def test_the_previous_checkpoint_of_a_cuda_run_loads_on_the_cpu_too(tmp_path):
    path = tmp_path / "checkpoint.pt"
    saved_on_cuda(previous_checkpoint(path))
    path.write_bytes(b"truncated")  # the latest is unreadable: resuming falls back to the previous one
    assert load_resumable_checkpoint(path)["learner"]["weight"].device == torch.device("cpu")


def test_map_location_is_passed_through(tmp_path):
    path = save_checkpoint({"weight": torch.ones(2)}, tmp_path / "checkpoint.pt")
    assert load_checkpoint(path, map_location=None)["weight"].device == torch.device("cpu")
    assert load_checkpoint(path, map_location="meta")["weight"].device == torch.device("meta")
