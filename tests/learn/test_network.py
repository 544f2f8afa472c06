"""Export round trips: TorchScript via load_policy, ONNX against TorchScript, 200 px vs coarse path."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from milo.learn.network import load_onnx
from milo.learn.train import latest_checkpoint, policy_from_checkpoint
from milo.nav.policy import METADATA_FILE, POLICY_ENV_VAR, PolicyFileError, find_default_policy, load_policy
from milo.sim import make_vec_env

from .conftest import TINY, tiny


def test_torchscript_round_trip(tiny_export: tuple[Path, Path]) -> None:
    policy = load_policy(tiny_export[0])
    obs = np.random.default_rng(0).integers(0, 256, (3, 9, 200, 200), dtype=np.uint8)
    act = policy.act(obs)
    assert act.shape == (3, 3) and act.dtype == np.float32
    assert np.all(np.abs(act) <= 1.0)
    assert policy.metadata.extra["train_obs_size_px"] == TINY.obs_size_px
    policy.reset()


def test_mismatched_or_corrupt_policy_is_refused(tiny_export: tuple[Path, Path], tmp_path: Path) -> None:
    src = tiny_export[0]
    foreign = tmp_path / "foreign.pt"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(foreign, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith(f"extra/{METADATA_FILE}"):
                meta = json.loads(data)
                meta["obs_size_px"] = 100
                data = json.dumps(meta).encode()
            zout.writestr(item, data)
    with pytest.raises(PolicyFileError, match="obs_size_px is 100"):
        load_policy(foreign)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(src.read_bytes()[:5000])
    with pytest.raises(PolicyFileError, match="not a readable TorchScript policy"):
        load_policy(corrupt)
    with pytest.raises(PolicyFileError, match="not found"):
        load_policy(tmp_path / "missing.pt")


def assert_onnx_equals_torchscript(pt: Path, onnx_path: Path, x: np.ndarray) -> None:
    run, meta = load_onnx(onnx_path)
    assert meta.obs_size_px == 200
    ts = torch.jit.load(str(pt))
    with torch.inference_mode():
        want = ts(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(run(x), want, rtol=1e-4, atol=1e-5)


def test_onnx_equals_torchscript(tiny_export: tuple[Path, Path], tmp_path: Path) -> None:
    assert_onnx_equals_torchscript(*tiny_export, np.random.default_rng(1).random((2, 9, 200, 200), dtype=np.float32))
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(tiny_export[1].read_bytes()[:2000])
    with pytest.raises(PolicyFileError, match="not a valid ONNX model"):
        load_onnx(corrupt)


def test_200px_path_equals_coarse_path_on_sim_observations(tiny_run: Path) -> None:
    policy, config, _ = policy_from_checkpoint(latest_checkpoint(tiny_run))
    fine = make_vec_env(3, seed=5, obs_size_px=200)
    coarse = make_vec_env(3, seed=5, obs_size_px=config.obs_size_px)
    a, _ = fine.reset()
    b, _ = coarse.reset()
    for _ in range(3):
        zeros = np.zeros((3, 3), dtype=np.float32)
        a, *_ = fine.step(zeros)
        b, *_ = coarse.step(zeros)
    k = config.stride_px
    assert np.mean(a[..., k // 2::k, k // 2::k] == b) > 0.995
    with torch.inference_mode():
        out_fine = policy(torch.from_numpy(a).float() / 255)
        out_coarse = policy.forward_coarse(torch.from_numpy(b).float() / 255)
        out_sliced = policy.forward_coarse(torch.from_numpy(np.ascontiguousarray(a[..., k // 2::k, k // 2::k])) / 255)
    torch.testing.assert_close(out_fine, out_sliced)
    torch.testing.assert_close(out_fine, out_coarse, atol=0.05, rtol=0.0)


def test_padded_cnn_trains_and_exports_through_both_formats(tmp_path: Path) -> None:
    from milo.learn.train import export_checkpoint, train

    result = train(tiny(cnn_padding="zeros", max_iterations=1), tmp_path / "padded", progress=False)
    pt, onnx_path = export_checkpoint(result.checkpoint, tmp_path / "padded_policy")
    x = np.random.default_rng(2).random((2, 9, 200, 200), dtype=np.float32)
    assert_onnx_equals_torchscript(pt, onnx_path, x)
    assert load_policy(pt).act((x * 255).astype(np.uint8)).shape == (2, 3)


def test_default_policy_is_the_highest_version_not_the_last_name(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(POLICY_ENV_VAR, raising=False)
    (tmp_path / "policies").mkdir()
    for name in ("milo_cnn_v9.pt", "milo_cnn_v10.pt", "milo_cnn_v2.pt"):
        (tmp_path / "policies" / name).write_bytes(b"")
    assert find_default_policy((tmp_path,)) == tmp_path / "policies" / "milo_cnn_v10.pt"
    monkeypatch.setenv(POLICY_ENV_VAR, "/elsewhere/p.pt")
    assert find_default_policy((tmp_path,)) == Path("/elsewhere/p.pt")
