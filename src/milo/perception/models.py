"""Model-backed perception stages: SegFormer and SAM-family walkable segmentation, YOLO detection and
Depth Anything V2 metric depth, plus ``build_pipeline`` that picks stages by name.

Heavy packages (torch, transformers, ultralytics) are imported inside the functions that need
them. Each model loads from ``milo.perception.weights.resolve_weights`` (path, environment
variable, cache folder, hub only when allowed) or is built from a configuration with random
weights (``from_config``) for tests; both go through the same ``segment`` / ``predict`` /
``detect`` code.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from milo.perception.depth import DepthCalibration
from milo.perception.detection import PERSON, Detection, HogPeopleDetector
from milo.perception.errors import BackendUnavailableError
from milo.perception.ground import GroundSeedSegmenter
from milo.perception.segmentation import ColourSeedSegmenter, SegmentationResult, check_rgb, prompt_points
from milo.perception.weights import DEPTH_ANYTHING, MOBILE_SAM, SEGFORMER, YOLO26N, resolve_weights

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)

WALKABLE_CLASS_NAMES: tuple[str, ...] = ("floor", "road", "sidewalk", "path", "pavement", "earth", "dirt track", "rug")
"""Class names (ADE20K and sidewalk fine-tunes) counted as walkable by SegFormer."""


def _ultralytics() -> Any:
    """Import Ultralytics, or explain why it cannot be used (it needs a torchvision built for this torch)."""
    try:
        import ultralytics
    except Exception as e:
        raise BackendUnavailableError(
            f"ultralytics cannot be imported ({type(e).__name__}: {e}); it needs torchvision matching the "
            "installed torch (install the 'perception' extra where a matching torchvision exists), or use "
            "the weight-free stages (--segmenter colour --detector hog)"
        ) from e
    return ultralytics


def _normalised(image: np.ndarray, size_hw: tuple[int, int]) -> Any:
    import torch

    x = cv2.resize(image, (size_hw[1], size_hw[0]), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    x = (x - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


class SegformerSegmenter:
    """SegFormer (transformers) dense segmentation; walkable = any of the model's walkable classes."""

    name = "segformer"

    def __init__(self, model: Any, walkable_ids: Sequence[int], input_size_hw: tuple[int, int] = (512, 512)) -> None:
        if not walkable_ids:
            raise ValueError("SegFormer segmenter: no walkable class ids")
        self.model = model.eval()
        self.walkable_ids = np.asarray(sorted(walkable_ids), dtype=np.int64)
        self.input_size_hw = input_size_hw

    @classmethod
    def from_pretrained(cls, path: str | None = None, allow_download: bool = False,
                        walkable_names: Sequence[str] = WALKABLE_CLASS_NAMES) -> SegformerSegmenter:
        """Load weights (see ``resolve_weights``); walkable ids come from the model's ``id2label``."""
        from transformers import SegformerForSemanticSegmentation

        source = resolve_weights(SEGFORMER, path, allow_download)
        model = SegformerForSemanticSegmentation.from_pretrained(source, local_files_only=not allow_download)
        names = {n.lower() for n in walkable_names}
        ids = [int(i) for i, n in model.config.id2label.items() if str(n).lower() in names]
        return cls(model, ids)

    @classmethod
    def from_config(cls, config: Any, walkable_ids: Sequence[int], input_size_hw: tuple[int, int] = (512, 512),
                    seed: int = 0) -> SegformerSegmenter:
        """The architecture of ``config`` (a ``SegformerConfig``) with random weights."""
        import torch
        from transformers import SegformerForSemanticSegmentation

        torch.manual_seed(seed)
        return cls(SegformerForSemanticSegmentation(config), walkable_ids, input_size_hw)

    def segment(self, image: np.ndarray) -> SegmentationResult:
        import torch

        image = check_rgb(image, "SegFormer segmentation")
        h, w = image.shape[:2]
        with torch.inference_mode():
            logits = self.model(pixel_values=_normalised(image, self.input_size_hw)).logits
            logits = torch.nn.functional.interpolate(logits, size=(h, w), mode="bilinear", align_corners=False)
        labels = logits.argmax(dim=1)[0].numpy()
        return SegmentationResult(mask=np.isin(labels, self.walkable_ids), method=self.name, degraded=False)


class DepthAnythingEstimator:
    """Depth Anything V2 metric (transformers): depth along the optical axis in metres, then the LiDAR
    calibration ``calibration`` (scale and offset; identity until fitted)."""

    name = "depth-anything"

    def __init__(self, model: Any, input_size_hw: tuple[int, int] = (280, 630),
                 calibration: DepthCalibration | None = None) -> None:
        patch = 14
        if input_size_hw[0] % patch or input_size_hw[1] % patch:
            raise ValueError(f"Depth Anything input size {input_size_hw} must be a multiple of {patch} px")
        self.model = model.eval()
        self.input_size_hw = input_size_hw
        self.calibration = calibration or DepthCalibration()

    @classmethod
    def from_pretrained(cls, path: str | None = None, allow_download: bool = False) -> DepthAnythingEstimator:
        """Load weights (see ``resolve_weights``)."""
        from transformers import DepthAnythingForDepthEstimation

        source = resolve_weights(DEPTH_ANYTHING, path, allow_download)
        return cls(DepthAnythingForDepthEstimation.from_pretrained(source, local_files_only=not allow_download))

    @classmethod
    def from_config(cls, config: Any, input_size_hw: tuple[int, int] = (280, 630),
                    seed: int = 0) -> DepthAnythingEstimator:
        """The architecture of ``config`` (a ``DepthAnythingConfig``) with random weights."""
        import torch
        from transformers import DepthAnythingForDepthEstimation

        torch.manual_seed(seed)
        return cls(DepthAnythingForDepthEstimation(config), input_size_hw)

    def predict_raw(self, image: np.ndarray) -> np.ndarray:
        """Uncalibrated (H, W) float32 depth map of a rectified frame."""
        import torch

        image = check_rgb(image, "Depth Anything")
        h, w = image.shape[:2]
        with torch.inference_mode():
            depth = self.model(pixel_values=_normalised(image, self.input_size_hw)).predicted_depth
            depth = torch.nn.functional.interpolate(depth[:, None], size=(h, w), mode="bilinear", align_corners=False)
        return depth[0, 0].numpy().astype(np.float32)

    def predict(self, image: np.ndarray) -> np.ndarray:
        return self.calibration.apply(self.predict_raw(image))


class YoloDetector:
    """Ultralytics YOLO (YOLO26n by default): objects and people."""

    name = "yolo"
    degraded = False

    def __init__(self, model: Any, min_score: float = 0.25) -> None:
        self.model = model
        self.min_score = min_score

    @classmethod
    def from_pretrained(cls, path: str | None = None, allow_download: bool = False) -> YoloDetector:
        """Load weights (see ``resolve_weights``)."""
        yolo = _ultralytics().YOLO
        return cls(yolo(resolve_weights(YOLO26N, path, allow_download)))

    @classmethod
    def from_config(cls, yaml_name: str = "yolo26n.yaml") -> YoloDetector:
        """The architecture of an Ultralytics model yaml with random weights."""
        return cls(_ultralytics().YOLO(yaml_name))

    def detect(self, image: np.ndarray) -> list[Detection]:
        image = check_rgb(image, "YOLO detection")
        res = self.model.predict(np.ascontiguousarray(image[..., ::-1]), verbose=False, conf=self.min_score)[0]
        boxes = res.boxes
        out = []
        for xyxy, cls, conf in zip(boxes.xyxy.cpu().numpy(), boxes.cls.cpu().numpy(), boxes.conf.cpu().numpy(),
                                   strict=True):
            name = str(res.names[int(cls)])
            out.append(Detection(box_px=tuple(float(v) for v in xyxy), label=PERSON if name == PERSON else name,
                                 score=float(conf)))
        return out


class SamSegmenter:
    """SAM-family promptable segmentation (Ultralytics SAM / MobileSAM) from points near the lower centre."""

    name = "sam"

    def __init__(self, model: Any, points: np.ndarray | None = None) -> None:
        self.model = model
        self.points = points

    @classmethod
    def from_pretrained(cls, path: str | None = None, allow_download: bool = False) -> SamSegmenter:
        """Load MobileSAM (or any Ultralytics SAM checkpoint) weights (see ``resolve_weights``)."""
        sam = _ultralytics().SAM
        return cls(sam(resolve_weights(MOBILE_SAM, path, allow_download)))

    def segment(self, image: np.ndarray) -> SegmentationResult:
        image = check_rgb(image, "SAM segmentation")
        h, w = image.shape[:2]
        pts = prompt_points(w, h) if self.points is None else np.asarray(self.points, dtype=int)
        res = self.model(np.ascontiguousarray(image[..., ::-1]), points=[pts.tolist()], labels=[[1] * len(pts)],
                         verbose=False)[0]
        if res.masks is None:
            return SegmentationResult(mask=np.zeros((h, w), dtype=bool), method=self.name, degraded=False)
        masks = res.masks.data.cpu().numpy().astype(bool)
        mask = masks.any(axis=0)
        if mask.shape != (h, w):
            mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
        return SegmentationResult(mask=mask, method=self.name, degraded=False)


SEGMENTERS: tuple[str, ...] = ("ground", "colour", "segformer", "sam")
"""Segmenter names ``build_pipeline`` takes: the weight-free default (``ground``: region growing with an edge
barrier, ``milo.perception.ground``), the earlier colour-only growth (``colour``), and the two model-backed ones."""


def build_pipeline(*, segmenter: str = "ground", detector: str = "hog", depth: str = "none",
                   allow_download: bool = False) -> Any:
    """A ``PerceptionPipeline`` with stages chosen by name (the ``milo perceive`` options)."""
    from milo.perception.pipeline import PerceptionPipeline

    segmenters = {"ground": GroundSeedSegmenter, "colour": ColourSeedSegmenter,
                  "segformer": lambda: SegformerSegmenter.from_pretrained(allow_download=allow_download),
                  "sam": lambda: SamSegmenter.from_pretrained(allow_download=allow_download)}
    detectors = {"lidar": lambda: None, "hog": HogPeopleDetector,
                 "yolo": lambda: YoloDetector.from_pretrained(allow_download=allow_download)}
    depths = {"none": lambda: None, "depth-anything": lambda: DepthAnythingEstimator.from_pretrained(
        allow_download=allow_download)}
    for kind, table, key in (("segmenter", segmenters, segmenter), ("detector", detectors, detector),
                             ("depth", depths, depth)):
        if key not in table:
            raise ValueError(f"unknown {kind} {key!r}: expected one of {sorted(table)}")
    return PerceptionPipeline(segmenter=segmenters[segmenter](), detector=detectors[detector](), depth=depths[depth]())
