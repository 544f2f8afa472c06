"""The deployable policy network and its exports (TorchScript for the robot, ONNX for others).

Training runs rsl-rl's ``CNNModel`` on the sim's coarse render (``obs_size_px``). The robot
feeds the contract's 200 px BEV, so the exported module first samples the same pixel centres
the coarse render samples, ``x[..., k//2::k, k//2::k]`` with k = 200 / ``obs_size_px``, then
runs the trained CNN and MLP and returns the Gaussian's mean: one network, two input sizes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from milo.nav.policy import PolicyFileError, PolicyMetadata, save_policy
from milo.spec import BEV_SIZE_PX, FRAME_STACK

ONNX_INPUT = "bev"
ONNX_OUTPUT = "action_mean"


class BevPolicy(nn.Module):
    """(N, 9, 200, 200) float BEV in [0, 1] -> (N, 3) mean action (unclipped)."""

    def __init__(self, cnn: nn.Module, mlp: nn.Module, deterministic_output: nn.Module, stride_px: int) -> None:
        super().__init__()
        self.cnn = cnn
        self.mlp = mlp
        self.deterministic_output = deterministic_output
        self.stride_px = stride_px
        self.offset_px = stride_px // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x[:, :, self.offset_px::self.stride_px, self.offset_px::self.stride_px]
        return self.deterministic_output(self.mlp(self.cnn(x)))

    def forward_coarse(self, x: torch.Tensor) -> torch.Tensor:
        """The same network on an image already at the training resolution (the sim's coarse render)."""
        return self.deterministic_output(self.mlp(self.cnn(x)))


def bev_policy_from_actor(actor: Any, stride_px: int) -> BevPolicy:
    """A CPU copy of an rsl-rl ``CNNModel`` actor with one image group, behind the 200 px slicing.

    Uses rsl-rl's own TorchScript export view (``as_jit``) for the copy, so what is exported is
    what rsl-rl itself would export; the BEV adapter's only group needs no 1-D normaliser.
    """
    jit = actor.as_jit()
    if len(jit.cnns) != 1 or not isinstance(jit.obs_normalizer, nn.Identity):
        raise ValueError("the milo policy has exactly one image group and no 1-D observations")
    return BevPolicy(jit.cnns[0], jit.mlp, jit.deterministic_output, stride_px).cpu().eval()


def export_torchscript(policy: BevPolicy, path: str | Path, metadata: PolicyMetadata) -> Path:
    """TorchScript file with metadata, loadable by ``milo.nav.policy.load_policy``; atomic."""
    return save_policy(policy.eval(), path, metadata)


def export_onnx(policy: BevPolicy, path: str | Path, metadata: PolicyMetadata) -> Path:
    """ONNX file (dynamic batch) with the same metadata as ``milo.json`` in its metadata_props; atomic."""
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    dummy = torch.zeros(1, 3 * FRAME_STACK, BEV_SIZE_PX, BEV_SIZE_PX)
    torch.onnx.export(
        policy.eval(), (dummy,), str(tmp), input_names=[ONNX_INPUT], output_names=[ONNX_OUTPUT],
        dynamic_axes={ONNX_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}}, opset_version=18, dynamo=False,
    )
    model = onnx.load(str(tmp))
    entry = model.metadata_props.add()
    entry.key, entry.value = "milo.json", metadata.to_json()
    onnx.save(model, str(tmp))
    tmp.replace(path)
    return path


def load_onnx(path: str | Path) -> tuple[Any, PolicyMetadata]:
    """Load and check an ONNX policy: (a callable (N, 9, 200, 200) float32 -> (N, 3), its metadata).

    Runs with onnxruntime when it is installed, else with onnx's reference evaluator (slow but
    dependency-free). Refuses files without milo metadata or for another BEV contract.
    """
    import onnx

    from milo.nav.policy import check_metadata

    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: ONNX policy file not found")
    try:
        model = onnx.load(str(path))
        onnx.checker.check_model(model)
    except Exception as e:  # onnx raises DecodeError / ValidationError for corrupt files
        raise PolicyFileError(f"{path}: not a valid ONNX model ({type(e).__name__}: {e})") from e
    props = {p.key: p.value for p in model.metadata_props}
    if "milo.json" not in props:
        raise PolicyFileError(f"{path}: ONNX model has no milo.json metadata; export it with milo.learn.network")
    meta = PolicyMetadata.from_json(props["milo.json"], str(path))
    check_metadata(meta, str(path))
    try:
        import onnxruntime as ort

        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])

        def run(x: np.ndarray) -> np.ndarray:
            return session.run([ONNX_OUTPUT], {ONNX_INPUT: np.asarray(x, dtype=np.float32)})[0]
    except ImportError:
        from onnx.reference import ReferenceEvaluator

        evaluator = ReferenceEvaluator(model)

        def run(x: np.ndarray) -> np.ndarray:
            return evaluator.run([ONNX_OUTPUT], {ONNX_INPUT: np.asarray(x, dtype=np.float32)})[0]
    return run, meta
