"""The onboard perception assembly: LiDAR, camera and handle streams in, the policy's BEV out.

Each stream has its own entry point, called at its own rate (LiDAR 5 Hz, camera 4 Hz, handle
18 Hz); ``bev`` fuses the latest state of every stage. A stage that is missing, stale or could
not use its last input makes the BEV ``degraded`` with the reason, never silently wrong.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from milo.geometry import GO2, RobotGeometry, world_to_body
from milo.perception.depth import DepthCalibration, DepthEstimator, calibrate_depth, depth_pedestrian
from milo.perception.detection import PERSON, Detection, Detector, floor_projection_pedestrian, link_detections
from milo.perception.errors import PerceptionInputError, TimestampError
from milo.perception.floor import IGNORE, WALKABLE, FloorConfig, FloorGrid
from milo.perception.fusion import fuse
from milo.perception.ground import GroundSeedSegmenter
from milo.perception.handle import HandleCalibration, HandlerEstimate, estimate_handler
from milo.perception.objects import ClusterConfig, LidarObjects, PedestrianEstimate, sort_occupancy
from milo.perception.segmentation import SegmentationResult, WalkableSegmenter
from milo.perception.types import CameraFrame, HandleReading, LidarScan
from milo.perception.voxel import Occupancy, UpdateReport, VoxelMap, VoxelMapConfig
from milo.rates import STALE
from milo.spec import DEFAULT_VIEWPORT_M


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """Stage configurations and staleness bounds."""

    voxel: VoxelMapConfig = field(default_factory=VoxelMapConfig)
    """LiDAR voxel map."""
    floor: FloorConfig = field(default_factory=FloorConfig)
    """Floor layer."""
    clusters: ClusterConfig = field(default_factory=ClusterConfig)
    """Occupancy cluster sorting."""
    handle: HandleCalibration = field(default_factory=HandleCalibration)
    """Handle encoder calibration."""
    viewport_m: float = DEFAULT_VIEWPORT_M
    """BEV viewport."""
    lidar_stale_s: float = STALE.lidar_s
    """The LiDAR layer is stale when its latest sweep is older than this (``milo.rates.STALE``)."""
    camera_stale_s: float = STALE.camera_s
    """The camera layers are stale beyond this."""
    handle_stale_s: float = STALE.handle_s
    """The handler is stale beyond this."""
    pedestrian_merge_m: float = 0.7
    """A camera-only pedestrian closer than this to a LiDAR one is the same person."""
    track_gate_m: float = 0.8
    """A LiDAR pedestrian this close to where a track was predicted continues that track."""
    track_velocity_gain: float = 0.6
    """Weight of the newest velocity measurement in a track's velocity (exponential smoothing)."""
    max_speed_mps: float = 3.0
    """Velocities above this (a bad association) are not believed."""


@dataclass(frozen=True, kw_only=True)
class FusedBev:
    """One BEV frame and how trustworthy it is."""

    labels: np.ndarray
    """(200, 200) uint8 labels."""
    degraded: tuple[str, ...]
    """Reasons the frame is degraded (weight-free stages, stale or missing inputs); empty when nominal."""
    pedestrians: tuple[PedestrianEstimate, ...]
    """Pedestrians painted (odom)."""
    handler: HandlerEstimate | None
    """Handler painted (body frame)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class CameraAnalysis:
    """What the image alone gives: the walkable mask and the detections."""

    segmentation: SegmentationResult
    detections: list[Detection]


class PerceptionPipeline:
    """LiDAR voxel map + walkable segmentation + detection + pedestrian depth + handle -> BEV."""

    def __init__(self, *, segmenter: WalkableSegmenter | None = None, detector: Detector | None = None,
                 depth: DepthEstimator | None = None, config: PipelineConfig | None = None,
                 geometry: RobotGeometry = GO2) -> None:
        self.config = config or PipelineConfig()
        self.segmenter = segmenter or GroundSeedSegmenter()
        if hasattr(self.segmenter, "reset"):
            self.segmenter.reset()  # a segmenter that remembers the ground walked on starts afresh with a run
        self.detector = detector
        self.depth = depth
        self.geometry = geometry
        self.voxels = VoxelMap(self.config.voxel)
        self.floor = FloorGrid(self.config.floor)
        self.timings_s: dict[str, list[float]] = {}
        self._lidar: LidarObjects | None = None
        self._occupancy: Occupancy | None = None
        self._lidar_report: UpdateReport | None = None
        self._lidar_stamp = -math.inf
        self._camera_stamp = -math.inf
        self._camera_peds: list[PedestrianEstimate] = []
        self._detections: list[Detection] = []
        self._segmentation: SegmentationResult | None = None
        self._handler: HandlerEstimate | None = None
        self._handle_error: str | None = None
        self.depth_calibration = DepthCalibration()
        """Latest LiDAR fit of the depth network's scale and offset."""

    def _time(self, stage: str, t0: float) -> None:
        self.timings_s.setdefault(stage, []).append(time.perf_counter() - t0)

    @property
    def segmentation(self) -> SegmentationResult | None:
        """Latest walkable mask."""
        return self._segmentation

    @property
    def detections(self) -> list[Detection]:
        """Latest camera detections."""
        return self._detections

    @property
    def lidar_stamp_s(self) -> float:
        """Stamp of the newest sweep in the map (-inf before the first)."""
        return self._lidar_stamp

    @property
    def camera_stamp_s(self) -> float:
        """Stamp of the newest camera frame on the floor (-inf before the first)."""
        return self._camera_stamp

    @property
    def handle_error(self) -> str | None:
        """Why the last handle reading could not place the handler (None when it could)."""
        return self._handle_error

    def walkable(self, pose: np.ndarray, viewport_m: float) -> np.ndarray:
        """(200, 200) bool BEV of the floor segmented walkable so far, for a robot at ``pose``."""
        return self.floor.sample(pose, viewport_m) == WALKABLE

    @property
    def lidar_objects(self) -> LidarObjects | None:
        """Latest sorted LiDAR occupancy."""
        return self._lidar

    def on_lidar(self, scan: LidarScan, pose: np.ndarray, twist: np.ndarray = (0.0, 0.0, 0.0)) -> UpdateReport:
        """Fold one sweep into the voxel map and re-sort its occupancy."""
        t0 = time.perf_counter()
        report = self.voxels.update(scan, pose, twist)
        self._time("voxel_update", t0)
        self._lidar_report = report
        if report.degraded is None:
            self._lidar_stamp = scan.stamp_s
        t0 = time.perf_counter()
        occ = self.voxels.occupancy()
        self._occupancy = occ
        sensor = np.asarray(scan.sensor_origin_m[:2])
        previous = self._lidar.pedestrians if self._lidar is not None else []
        predicted = np.array([_predict(p, scan.stamp_s) for p in previous]).reshape(-1, 2)
        lidar = sort_occupancy(occ, pose, self.voxels.last_points(), sensor, self.config.clusters, predicted)
        peds = [self._track(p, previous, predicted, scan.stamp_s) for p in lidar.pedestrians]
        self._lidar = LidarObjects(wall_bands=lidar.wall_bands, objects=lidar.objects, pedestrians=peds,
                                   trail_cells=lidar.trail_cells)
        self.voxels.mark_dynamic(np.array([p.xy_m for p in self._lidar.pedestrians]).reshape(-1, 2),
                                 self.config.clusters.pedestrian_radius_m + 0.15)
        self.voxels.mark_dynamic_cells(self._lidar.trail_cells)
        self._time("lidar_objects", t0)
        return report

    def _track(self, p: PedestrianEstimate, previous: list[PedestrianEstimate], predicted: np.ndarray,
               stamp_s: float) -> PedestrianEstimate:
        """``p`` with the velocity of the track it continues (nearest prediction within the gate)."""
        cfg = self.config
        v = np.zeros(2)
        if len(predicted):
            d = np.linalg.norm(predicted - np.asarray(p.xy_m), axis=1)
            k = int(np.argmin(d))
            dt = stamp_s - previous[k].stamp_s
            if d[k] <= cfg.track_gate_m and dt > 1e-6:
                measured = (np.asarray(p.xy_m) - np.asarray(previous[k].xy_m)) / dt
                v = cfg.track_velocity_gain * measured + (1 - cfg.track_velocity_gain) * np.asarray(
                    previous[k].velocity_mps)
                if np.linalg.norm(v) > cfg.max_speed_mps:
                    v = np.zeros(2)
        return PedestrianEstimate(xy_m=p.xy_m, radius_m=p.radius_m, source=p.source,
                                  velocity_mps=(float(v[0]), float(v[1])), stamp_s=stamp_s)

    def on_camera(self, frame: CameraFrame, pose: np.ndarray) -> SegmentationResult:
        """Segment the walkable ground, detect, and project both onto the floor."""
        return self.integrate_camera(frame, self.analyse_camera(frame), pose)

    def analyse_camera(self, frame: CameraFrame) -> CameraAnalysis:
        """The image-only half of ``on_camera`` (segmentation and detection): it reads no pipeline state,
        so a runtime can run it outside the lock that guards the rest."""
        image = frame.camera.check_image(frame.image)
        t0 = time.perf_counter()
        seg = self.segmenter.segment(image)
        self._time("segmentation", t0)
        t0 = time.perf_counter()
        dets = self.detector.detect(image) if self.detector is not None else []
        self._time("detection", t0)
        return CameraAnalysis(segmentation=seg, detections=dets)

    def integrate_camera(self, frame: CameraFrame, analysis: CameraAnalysis, pose: np.ndarray) -> SegmentationResult:
        """Project an ``analyse_camera`` result of ``frame`` onto the floor and link its detections."""
        if frame.stamp_s < self._camera_stamp:
            raise TimestampError(
                f"camera frame at t={frame.stamp_s:.3f} s is older than the last (t={self._camera_stamp:.3f} s)")
        image = frame.image
        seg, dets = analysis.segmentation, analysis.detections
        mask = seg.mask.astype(np.uint8)
        for d in dets:
            u0, v0, u1, v1 = (int(round(v)) for v in d.box_px)
            mask[max(v0, 0):max(v1, 0), max(u0, 0):max(u1, 0)] = IGNORE
        t0 = time.perf_counter()
        occluders = None
        if self._occupancy is not None:
            occ = self._occupancy
            ring = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
            people = [_predict(p, frame.stamp_s) + p.radius_m * np.column_stack([np.cos(ring), np.sin(ring)])
                      for p in (self._lidar.pedestrians if self._lidar is not None else [])]
            occluders = np.concatenate([occ.centroid_xy_m[occ.occupied].astype(np.float64), *people])
        self.floor.update(mask, frame.camera, pose, frame.stamp_s, occluders)
        self._time("floor_projection", t0)
        radius = self.config.clusters.pedestrian_radius_m
        peds: list[PedestrianEstimate] = []
        if self._lidar is not None:
            t0 = time.perf_counter()
            objects, lidar_peds, unlinked = link_detections(frame.camera, pose, dets, self._lidar.objects,
                                                            self._lidar.pedestrians, radius)
            self._lidar = LidarObjects(wall_bands=self._lidar.wall_bands, objects=objects, pedestrians=lidar_peds,
                                       trail_cells=self._lidar.trail_cells)
            self._time("linking", t0)
        else:
            unlinked = dets
        people = [d for d in unlinked if d.label == PERSON]
        if people and self.depth is not None:
            t0 = time.perf_counter()
            depth_map = self._calibrated_depth(image, frame, pose)
            for d in people:
                p = depth_pedestrian(frame.camera, depth_map, d, pose, radius)
                if p is not None:
                    peds.append(p)
            self._time("depth", t0)
        else:
            for d in people:
                p = floor_projection_pedestrian(frame.camera, d, pose, radius)
                if p is not None:
                    peds.append(p)
        self._camera_peds = peds
        self._detections = dets
        self._segmentation = seg
        self._camera_stamp = frame.stamp_s
        return seg

    def _calibrated_depth(self, image: np.ndarray, frame: CameraFrame, pose: np.ndarray) -> np.ndarray:
        """The depth network's map, refitted (scale, offset) to the latest sweep's points in view; the
        previous fit is kept when too few points are in view."""
        depth = self.depth.predict(image)
        pts = self.voxels.last_points()
        if len(pts):
            body = np.column_stack([world_to_body(pose, pts[:, :2]), pts[:, 2]])
            with contextlib.suppress(PerceptionInputError):  # too few points in view: keep the last fit
                self.depth_calibration = calibrate_depth(depth, frame.camera, body)
        return self.depth_calibration.apply(depth)

    def on_handle(self, reading: HandleReading) -> HandlerEstimate | None:
        """Update the handler from the encoders; an out-of-range reading drops the handler (and says why
        in the next BEV) instead of drawing it in a wrong place."""
        if self._handler is not None and reading.stamp_s < self._handler.stamp_s:
            raise TimestampError(
                f"handle reading at t={reading.stamp_s:.3f} s is older than the last (t={self._handler.stamp_s:.3f} s)")
        try:
            self._handler = estimate_handler(reading, self.config.handle, self.geometry)
            self._handle_error = None
        except PerceptionInputError as e:
            self._handler = None
            self._handle_error = str(e)
        return self._handler

    def bev(self, pose: np.ndarray, t_s: float) -> FusedBev:
        """The BEV of a robot at ``pose`` at time ``t_s`` from the latest state of every stage."""
        t0 = time.perf_counter()
        cfg = self.config
        reasons: list[str] = []
        lidar_ok = t_s - self._lidar_stamp <= cfg.lidar_stale_s
        camera_ok = t_s - self._camera_stamp <= cfg.camera_stale_s
        if not lidar_ok:
            reasons.append("lidar missing or stale" if self._lidar_report is None or self._lidar_report.degraded is None
                           else f"lidar: {self._lidar_report.degraded}")
        if not camera_ok:
            reasons.append("camera missing or stale")
        handler = self._handler
        if self._handle_error is not None:
            reasons.append(f"handle: {self._handle_error}")
        elif handler is None or t_s - handler.stamp_s > cfg.handle_stale_s:
            reasons.append("handle missing or stale")
            handler = None
        if self._segmentation is not None and self._segmentation.degraded:
            reasons.append(f"segmentation: weight-free {self._segmentation.method}")
        if self.detector is None or self.detector.degraded:
            reasons.append("detection: weight-free (LiDAR clusters" + (" + HOG)" if self.detector else ")"))
        lidar = self._lidar if lidar_ok else None
        peds = [PedestrianEstimate(xy_m=tuple(_predict(p, t_s)), radius_m=p.radius_m, source=p.source,
                                   velocity_mps=p.velocity_mps, stamp_s=t_s)
                for p in lidar.pedestrians] if lidar is not None else []
        if camera_ok:
            for p in self._camera_peds:
                if all(math.dist(p.xy_m, q.xy_m) > cfg.pedestrian_merge_m for q in peds):
                    peds.append(p)
        labels = fuse(
            pose,
            floor_states=self.floor.sample(pose, cfg.viewport_m) if self._camera_stamp > -math.inf else None,
            wall_bands_odom=lidar.wall_bands if lidar is not None else None,
            objects=lidar.objects if lidar is not None else (),
            pedestrians=peds, handler=handler, viewport_m=cfg.viewport_m, geometry=self.geometry,
        )
        self._time("fusion", t0)
        return FusedBev(labels=labels, degraded=tuple(reasons), pedestrians=tuple(peds), handler=handler)


def _predict(p: PedestrianEstimate, t_s: float) -> np.ndarray:
    """Where a tracked pedestrian is at ``t_s``, at constant velocity."""
    return np.asarray(p.xy_m) + np.asarray(p.velocity_mps) * (t_s - p.stamp_s)
