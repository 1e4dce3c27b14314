"""``--device``: SB3's names, resolved once (``sb3_corridor.device``)."""

from __future__ import annotations

import pytest
import torch

from sb3_corridor.device import check_device_name, resolve_device
from sb3_corridor.sim.config import ConfigError


@pytest.mark.parametrize("name", ["auto", "cpu", "cuda", "cuda:1"])
def test_sb3_s_device_names_are_accepted(name):
    assert check_device_name(name) == name


@pytest.mark.parametrize("name", ["gpu", "CUDA", "cuda:", "cuda:x", "", None, 0])
def test_other_names_are_one_line(name):
    with pytest.raises(ConfigError, match="device must be auto, cpu, cuda or cuda:<index>"):
        check_device_name(name)


def test_auto_is_cuda_only_where_torch_sees_a_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu"
    assert resolve_device("cpu") == "cpu"
    with pytest.raises(ConfigError, match="torch sees no CUDA GPU"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("auto") == "cuda"
    assert resolve_device("cuda:0") == "cuda:0"
    with pytest.raises(ConfigError, match="torch sees 1 GPU"):
        resolve_device("cuda:1")
