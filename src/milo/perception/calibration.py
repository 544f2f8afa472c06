"""The camera calibration file: the Go2 front camera's fisheye model and the rectified pinhole camera the
perception sees, as ``milo calibrate camera`` writes it and the go2 backend and ``milo doctor`` read it."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from milo.errors import yaml_problem

if TYPE_CHECKING:
    from milo.perception.camera import FisheyeModel, FisheyeRectifier, PinholeCamera


class CalibrationError(ValueError):
    """A calibration that cannot be made or read; the message says what to do."""


@dataclass(frozen=True, kw_only=True)
class CameraCalibration:
    """The raw fisheye camera, the rectified pinhole camera the perception sees, and how good the fit was."""

    fisheye: FisheyeModel
    camera: PinholeCamera
    """Rectified intrinsics and the mounting on the body."""
    rms_px: float | None = None
    """Reprojection error of the fit (None for a calibration typed in by hand)."""
    images: int = 0
    """Checkerboard views the fit used."""
    path: Path | None = None
    """The file it was read from."""

    def rectifier(self) -> FisheyeRectifier:
        """The precomputed remap from raw frames to ``camera``."""
        from milo.perception.camera import FisheyeRectifier

        return FisheyeRectifier(self.fisheye, self.camera)

    def save(self, path: str | os.PathLike[str]) -> Path:
        import yaml

        f, k, e = self.fisheye, self.camera.intrinsics, self.camera.extrinsics
        data = {
            "raw": {"model": "fisheye", "size_px": [int(v) for v in f.raw_size_px],
                    "matrix": [[float(v) for v in row] for row in f.matrix],
                    "distortion": [float(v) for v in f.distortion], "rms_px": self.rms_px, "images": self.images},
            "rectified": {"width_px": k.width_px, "height_px": k.height_px, "fx_px": k.fx_px, "fy_px": k.fy_px,
                          "cx_px": k.cx_px, "cy_px": k.cy_px},
            "extrinsics": {"position_m": [float(v) for v in e.position_m], "pitch_down_rad": e.pitch_down_rad},
        }
        p = Path(path).expanduser()
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("# milo camera calibration (milo calibrate camera); extrinsics: measure them on your robot\n"
                     + yaml.safe_dump(data, sort_keys=False))
        return p


def load_camera_calibration(path: str | os.PathLike[str]) -> CameraCalibration:
    """Read a calibration file; ``CalibrationError`` names the file, the key and the fix."""
    import numpy as np
    import yaml

    from milo.perception.camera import CameraExtrinsics, CameraIntrinsics, FisheyeModel, PinholeCamera

    p = Path(path).expanduser()
    try:
        data = yaml.safe_load(p.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"no camera calibration at {p}: run `milo calibrate camera` (docs/robot.md, "
                               "'Calibrating the camera')") from None
    except OSError as e:
        raise CalibrationError(f"camera calibration {p}: cannot read it ({e})") from e
    except yaml.YAMLError as e:
        raise CalibrationError(f"camera calibration {p}: not YAML ({yaml_problem(e)})") from e
    where = f"camera calibration {p}"
    if not isinstance(data, dict):
        raise CalibrationError(f"{where}: expected a mapping with keys raw, rectified and extrinsics, "
                               f"got {type(data).__name__}")
    try:
        raw, rect, ext = data["raw"], data["rectified"], data["extrinsics"]
        bad = {k: v for k, v in dict(rect).items() if isinstance(v, bool) or not isinstance(v, int | float)
               or not math.isfinite(v) or v <= 0}
        if bad:
            key, value = next(iter(bad.items()))
            raise CalibrationError(f"{where}: rectified.{key} must be a positive number, got {value!r}")
        if raw.get("model") != "fisheye":
            raise CalibrationError(f"{where}: raw.model must be 'fisheye', got {raw.get('model')!r}")
        matrix = np.asarray(raw["matrix"], dtype=np.float64)
        distortion = np.asarray(raw["distortion"], dtype=np.float64)
        if matrix.shape != (3, 3) or distortion.shape != (4,) or not np.isfinite(matrix).all():
            raise CalibrationError(f"{where}: raw.matrix must be 3 x 3 and raw.distortion 4 numbers")
        fisheye = FisheyeModel(matrix=matrix, distortion=distortion, raw_size_px=tuple(int(v) for v in raw["size_px"]))
        camera = PinholeCamera(intrinsics=CameraIntrinsics(**rect),
                               extrinsics=CameraExtrinsics(position_m=tuple(float(v) for v in ext["position_m"]),
                                                           pitch_down_rad=float(ext["pitch_down_rad"])))
    except CalibrationError:
        raise
    except KeyError as e:
        raise CalibrationError(f"{where}: missing key {e}; write it again with `milo calibrate camera`") from None
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{where}: {e}") from None
    return CameraCalibration(fisheye=fisheye, camera=camera, rms_px=raw.get("rms_px"), images=int(raw.get("images", 0)),
                             path=p)
