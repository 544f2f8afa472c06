"""Model-backed stages built from their configurations with random weights, run end to end through the
same code path as real weights; weight resolution and its errors. transformers is in the 'test'
extra, so these never skip; the Ultralytics tests skip only where ultralytics cannot be imported."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from milo.perception.errors import BackendUnavailableError, MissingWeightsError
from milo.perception.weights import SEGFORMER, resolve_weights


def _ultralytics_reason() -> str | None:
    try:
        importlib.import_module("ultralytics")
    except Exception as e:
        return f"ultralytics cannot be imported here ({type(e).__name__}: {e})"
    return None


ULTRALYTICS_MISSING = _ultralytics_reason()


@pytest.fixture(scope="module")
def segformer():
    from transformers import SegformerConfig

    from milo.perception.models import SegformerSegmenter

    cfg = SegformerConfig(num_labels=3, hidden_sizes=[16, 32, 64, 128], decoder_hidden_size=64, depths=[1, 1, 1, 1],
                          num_attention_heads=[1, 2, 2, 4])
    return SegformerSegmenter.from_config(cfg, walkable_ids=[1], input_size_hw=(128, 256))


@pytest.fixture(scope="module")
def depth_anything():
    from transformers import DepthAnythingConfig, Dinov2Config

    from milo.perception.models import DepthAnythingEstimator

    backbone = Dinov2Config(hidden_size=32, num_hidden_layers=4, num_attention_heads=2, intermediate_size=64,
                            image_size=70, patch_size=14, out_features=["stage1", "stage2", "stage3", "stage4"],
                            reshape_hidden_states=False)
    cfg = DepthAnythingConfig(backbone_config=backbone, reassemble_hidden_size=32, neck_hidden_sizes=[8, 16, 32, 32],
                              fusion_hidden_size=16, head_hidden_size=8, depth_estimation_type="metric", max_depth=20)
    return DepthAnythingEstimator.from_config(cfg, input_size_hw=(140, 308))


def test_segformer_runs_inside_the_pipeline(segformer, demo_sensors):
    from milo.perception.pipeline import PerceptionPipeline

    res = segformer.segment(demo_sensors.camera_frame(np.array([3.0, 0.0, 0.0]), 4.0).image)
    assert res.mask.shape == (400, 900) and res.mask.dtype == bool and not res.degraded
    pipe = PerceptionPipeline(segmenter=segformer)
    pose = np.array([3.0, 0.0, 0.0])
    pipe.on_lidar(demo_sensors.lidar(pose, 4.0), pose)
    pipe.on_camera(demo_sensors.camera_frame(pose, 4.0), pose)
    assert not any(r.startswith("segmentation") for r in pipe.bev(pose, 4.0).degraded)


def test_depth_anything_predicts_and_calibrates_against_lidar(depth_anything, demo_sensors, demo_frame):
    from milo.geometry import world_to_body
    from milo.perception.depth import calibrate_depth

    raw = depth_anything.predict_raw(demo_frame.image)
    assert raw.shape == (400, 900) and raw.dtype == np.float32 and np.isfinite(raw).all()
    pose = np.array([3.0, 0.0, 0.0])
    pts = demo_sensors.lidar(pose, 4.0).points_odom_m.astype(np.float64)
    body = np.column_stack([world_to_body(pose, pts[:, :2]), pts[:, 2]])
    cal = calibrate_depth(raw, demo_frame.camera, body)
    assert np.isfinite([cal.scale, cal.offset_m, cal.residual_m]).all()
    depth_anything.calibration = cal
    np.testing.assert_allclose(depth_anything.predict(demo_frame.image), cal.apply(raw), rtol=1e-5)


def test_pipeline_places_camera_only_people_with_calibrated_depth(depth_anything, demo_sensors):
    from milo.perception.detection import PERSON, Detection
    from milo.perception.pipeline import PerceptionPipeline

    class OnePerson:
        name, degraded = "fixed", False

        def detect(self, image):
            return [Detection(box_px=(430.0, 60.0, 470.0, 160.0), label=PERSON, score=0.9)]

    pipe = PerceptionPipeline(detector=OnePerson(), depth=depth_anything)
    pose = np.array([3.0, 0.0, 0.0])
    pipe.on_lidar(demo_sensors.lidar(pose, 4.0), pose)
    pipe.on_camera(demo_sensors.camera_frame(pose, 4.0), pose)
    assert np.isfinite(pipe.depth_calibration.residual_m)
    assert [p.source for p in pipe.bev(pose, 4.0).pedestrians] in ([], ["depth"])


def test_depth_anything_input_must_fit_its_patches(depth_anything):
    from milo.perception.models import DepthAnythingEstimator

    with pytest.raises(ValueError, match="multiple of 14"):
        DepthAnythingEstimator(depth_anything.model, input_size_hw=(100, 300))


@pytest.mark.skipif(ULTRALYTICS_MISSING is not None, reason=ULTRALYTICS_MISSING or "")
def test_yolo_from_its_yaml_detects_through_the_interface(demo_frame):
    from milo.perception.models import YoloDetector

    dets = YoloDetector.from_config("yolo26n.yaml").detect(demo_frame.image)
    assert all(len(d.box_px) == 4 for d in dets)


@pytest.mark.skipif(ULTRALYTICS_MISSING is not None, reason=ULTRALYTICS_MISSING or "")
def test_mobile_sam_with_random_weights_segments_through_the_interface(tmp_path, demo_frame):
    import torch
    from ultralytics.models.sam.build import build_mobile_sam

    from milo.perception.models import SamSegmenter

    torch.manual_seed(0)
    torch.save(build_mobile_sam().state_dict(), tmp_path / "mobile_sam.pt")
    res = SamSegmenter.from_pretrained(str(tmp_path / "mobile_sam.pt")).segment(demo_frame.image)
    assert res.mask.shape == (400, 900) and res.mask.dtype == bool and not res.degraded


@pytest.mark.skipif(ULTRALYTICS_MISSING is None, reason="ultralytics imports here")
def test_yolo_and_sam_explain_a_broken_ultralytics():
    from milo.perception.models import SamSegmenter, YoloDetector

    with pytest.raises(BackendUnavailableError, match="torchvision"):
        YoloDetector.from_config()
    with pytest.raises(BackendUnavailableError, match="weight-free"):
        SamSegmenter.from_pretrained(allow_download=True)


def test_weights_resolve_from_path_env_and_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MILO_MODEL_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv(SEGFORMER.env_var, raising=False)
    with pytest.raises(MissingWeightsError, match="segformer-b0-finetuned-ade-512-512") as e:
        resolve_weights(SEGFORMER)
    assert str(tmp_path / "cache") in str(e.value) and SEGFORMER.env_var in str(e.value)
    assert resolve_weights(SEGFORMER, allow_download=True) == SEGFORMER.hub_id
    with pytest.raises(MissingWeightsError, match="does not exist"):
        resolve_weights(SEGFORMER, tmp_path / "nope")
    (tmp_path / "cache" / SEGFORMER.local_name).mkdir(parents=True)
    assert resolve_weights(SEGFORMER).endswith(SEGFORMER.local_name)
    monkeypatch.setenv(SEGFORMER.env_var, str(tmp_path / "typo"))
    with pytest.raises(MissingWeightsError, match=SEGFORMER.env_var):
        resolve_weights(SEGFORMER)


def test_segformer_weights_saved_locally_load_through_from_pretrained(segformer, tmp_path):
    from milo.perception.models import SegformerSegmenter

    segformer.model.config.id2label = {0: "wall", 1: "floor", 2: "sky"}
    segformer.model.config.label2id = {"wall": 0, "floor": 1, "sky": 2}
    segformer.model.save_pretrained(tmp_path / "seg")
    loaded = SegformerSegmenter.from_pretrained(str(tmp_path / "seg"))
    assert loaded.walkable_ids.tolist() == [1]


def test_build_pipeline_names_the_missing_weights(tmp_path, monkeypatch):
    from milo.perception.models import build_pipeline

    monkeypatch.setenv("MILO_MODEL_DIR", str(tmp_path))
    with pytest.raises(MissingWeightsError, match="Depth Anything"):
        build_pipeline(depth="depth-anything")
    with pytest.raises(ValueError, match="unknown detector"):
        build_pipeline(detector="rcnn")
    assert build_pipeline(detector="lidar").detector is None
