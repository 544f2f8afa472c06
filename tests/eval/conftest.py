"""Shared fixtures: a random-weight TorchScript policy built from a small real CNN."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def random_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch = pytest.importorskip("torch")
    from milo.nav.policy import PolicyMetadata, save_policy

    class TinyCnn(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = torch.nn.Conv2d(9, 8, kernel_size=8, stride=8)
            self.head = torch.nn.Linear(8, 3)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            h = torch.relu(self.conv(x)).mean(dim=(2, 3))
            return torch.tanh(self.head(h))

    torch.manual_seed(0)
    return save_policy(TinyCnn(), tmp_path_factory.mktemp("policy") / "random.pt", PolicyMetadata())
