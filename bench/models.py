"""The model-backed perception stages end to end on the CPU with random weights (their shipped architectures built
from configurations, through the same ``segment`` / ``predict`` / ``detect`` code as real weights), then the cores
of the two slowest exported to ONNX and run with ONNX Runtime (the path to the Jetson's TensorRT) on the same
input, against torch, in the same run.

- SegFormer-B0 (ADE20K: 150 classes, 512 x 512 input);
- Depth Anything V2 Small, metric (DINOv2-S/14 backbone, 280 x 630 input);
- YOLO26n (Ultralytics ``yolo26n.yaml``, 640 px);
- MobileSAM (Ultralytics; its random weights saved as a ``mobile_sam.pt`` and loaded by ``SamSegmenter``, 1024 px).

Needs torch, transformers, ultralytics, onnx and onnxruntime (an environment where Ultralytics imports; see
``docs/perception/README.md``); frames are the synthetic camera's (900 x 400).

    milo bench models [--repeats 5] [--threads 2] [--onnx-dir out/onnx]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import emit, provenance, summary

from milo.robot.sim_sensors import SimSensors
from milo.world.scenario import load_scenario


def segformer_b0() -> Any:
    from transformers import SegformerConfig

    from milo.perception.models import SegformerSegmenter

    return SegformerSegmenter.from_config(SegformerConfig(num_labels=150), walkable_ids=[3, 6, 11, 52])


def depth_anything_v2_small() -> Any:
    from transformers import DepthAnythingConfig, Dinov2Config

    from milo.perception.models import DepthAnythingEstimator

    backbone = Dinov2Config(hidden_size=384, num_hidden_layers=12, num_attention_heads=6, mlp_ratio=4, patch_size=14,
                            image_size=518, out_features=["stage3", "stage6", "stage9", "stage12"],
                            reshape_hidden_states=False)
    cfg = DepthAnythingConfig(backbone_config=backbone, reassemble_hidden_size=384,
                              neck_hidden_sizes=[48, 96, 192, 384], fusion_hidden_size=64, head_hidden_size=32,
                              depth_estimation_type="metric", max_depth=20)
    return DepthAnythingEstimator.from_config(cfg)


def yolo26n() -> Any:
    from milo.perception.models import YoloDetector

    return YoloDetector.from_config("yolo26n.yaml")


def mobile_sam(folder: Path) -> Any:
    import torch
    from ultralytics import SAM
    from ultralytics.models.sam.build import build_mobile_sam

    from milo.perception.models import SamSegmenter

    torch.manual_seed(0)
    path = folder / "mobile_sam.pt"
    torch.save(build_mobile_sam().state_dict(), path)
    return SamSegmenter(SAM(str(path)))


def cores(stages: dict[str, Any], image: np.ndarray) -> dict[str, tuple[Any, Any]]:
    """Each stage's network as one module and the tensor it sees for ``image``: what an ONNX export carries
    (the pre- and post-processing around it stay in Python)."""
    import torch

    from milo.perception.models import _normalised

    class Logits(torch.nn.Module):
        def __init__(self, model: Any, field: str) -> None:
            super().__init__()
            self.model, self.field = model, field

        def forward(self, pixel_values: torch.Tensor) -> torch.Tensor:
            return getattr(self.model(pixel_values=pixel_values), self.field)

    seg, depth, yolo, sam = (stages[k] for k in ("segformer", "depth_anything", "yolo26n", "mobile_sam"))
    return {
        "segformer": (Logits(seg.model, "logits"), _normalised(image, seg.input_size_hw)),
        "depth_anything": (Logits(depth.model, "predicted_depth"), _normalised(image, depth.input_size_hw)),
        "yolo26n": (yolo.model.model.eval(), torch.rand(1, 3, 288, 640)),  # 900 x 400 letterboxed
        "mobile_sam": (sam.model.model.image_encoder.eval(), torch.rand(1, 3, 1024, 1024)),
    }


def once_ms(fn: Any) -> float:
    t0 = time.perf_counter()
    fn()
    return 1e3 * (time.perf_counter() - t0)


def timed_ms(fn: Any, repeats: int) -> np.ndarray:
    """Milliseconds of ``repeats`` calls of ``fn`` after one untimed call."""
    fn()
    return np.array([once_ms(fn) for _ in range(repeats)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2, help="torch and ONNX Runtime intra-op threads")
    ap.add_argument("--onnx-dir", type=Path, default=None, help="keep the exported .onnx files here")
    args = ap.parse_args()

    import onnxruntime as ort
    import torch
    import ultralytics

    torch.set_num_threads(args.threads)
    image = SimSensors(world=load_scenario("demo_crossing"), seed=0).camera_frame(np.array([3.0, 0.0, 0.0]), 4.0).image
    tmp = tempfile.TemporaryDirectory()
    onnx_dir = args.onnx_dir or Path(tmp.name)
    onnx_dir.mkdir(parents=True, exist_ok=True)
    stages = {"segformer": segformer_b0(), "depth_anything": depth_anything_v2_small(), "yolo26n": yolo26n(),
              "mobile_sam": mobile_sam(Path(tmp.name))}
    calls = {"segformer": lambda s: s.segment(image), "depth_anything": lambda s: s.predict(image),
             "yolo26n": lambda s: s.detect(image), "mobile_sam": lambda s: s.segment(image)}
    result: dict = {"benchmark": "models", **provenance(),
                    "versions": {"torch": torch.__version__, "onnxruntime": ort.__version__,
                                 "ultralytics": ultralytics.__version__},
                    "config": {"repeats": args.repeats, "threads": args.threads, "image_hw": list(image.shape[:2])}}
    end_to_end = {}
    for name, stage in stages.items():
        with torch.inference_mode():
            end_to_end[name] = summary(timed_ms(lambda s=stage, n=name: calls[n](s), args.repeats))
        end_to_end[name]["parameters"] = sum(p.numel() for p in stage.model.parameters())
    result["end_to_end_ms"] = end_to_end

    slowest = sorted(end_to_end, key=lambda n: -end_to_end[n]["median"])[:2]
    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    options.inter_op_num_threads = 1
    onnx = {}
    for name, (module, x) in cores(stages, image).items():
        if name not in slowest:
            continue
        path = onnx_dir / f"{name}.onnx"
        with torch.no_grad():
            torch.onnx.export(module, (x,), str(path), input_names=["input"], output_names=["output"],
                              opset_version=17, dynamo=False)
            reference = module(x)
            reference = (reference[0] if isinstance(reference, tuple | list) else reference).numpy()
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        feed = {"input": x.numpy()}
        out = session.run(None, feed)[0]
        torch_ms, ort_ms = [], []
        for _ in range(args.repeats):  # interleaved, both warm: the same load on a shared machine
            with torch.inference_mode():
                torch_ms.append(once_ms(lambda m=module, x=x: m(x)))
            ort_ms.append(once_ms(lambda s=session, f=feed: s.run(None, f)))
        torch_ms, ort_ms = np.array(torch_ms), np.array(ort_ms)
        onnx[name] = {"input_shape": list(x.shape), "onnx_mb": round(path.stat().st_size / 1e6, 1),
                      "torch_ms": summary(torch_ms), "onnxruntime_ms": summary(ort_ms),
                      "speed_up": round(float(np.median(torch_ms) / np.median(ort_ms)), 2),
                      "max_abs_diff": float(np.abs(out - reference).max()),
                      "output_abs_max": float(np.abs(reference).max())}
    result["onnx"] = onnx
    emit(result)


if __name__ == "__main__":
    main()
