"""One local Ray for the module's tests (``ray.init(num_cpus=2)``; Ray has no local mode any more)
and a small real TorchScript policy."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest


@pytest.fixture(scope="session")
def ray_session() -> Iterator[ModuleType]:
    ray = pytest.importorskip("ray")
    from milo.scale.executor import WORKER_ENV

    # the executors' worker environment, so that the workers Ray starts with it are the ones they use
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             runtime_env={"env_vars": WORKER_ENV})
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch = pytest.importorskip("torch")
    from milo.nav.policy import PolicyMetadata, save_policy

    class TinyCnn(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = torch.nn.Conv2d(9, 8, kernel_size=8, stride=8)
            self.head = torch.nn.Linear(8, 3)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.tanh(self.head(torch.relu(self.conv(x)).mean(dim=(2, 3))))

    torch.manual_seed(0)
    return save_policy(TinyCnn(), tmp_path_factory.mktemp("policy") / "tiny.pt", PolicyMetadata())
