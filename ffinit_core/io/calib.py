"""Calibration YAML in its three flavours (DESIGN.md §4), each saying which direction it used.

- Kalibr camchain-imucam (TUM-VI): ``cam0.T_cam_imu`` maps IMU points into the camera, so
  T_I_C is its inverse.
- EuRoC ``sensor.yaml``: ``T_BS`` maps sensor points into the body frame, and the body is the
  IMU (imu0's own T_BS, identity in EuRoC, is composed in when given): T_I_C = T_BS.
- OpenCV FileStorage (``%YAML:1.0`` header, ``!!opencv-matrix`` nodes): the same keys as
  above, or ``camera_matrix`` / ``distortion_coefficients`` / ``image_width`` /
  ``image_height`` and a transform named T_BS, T_I_C, T_imu_cam (camera -> IMU) or T_cam_imu,
  T_C_I (IMU -> camera).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ffinit_core.camera import CameraModel
from ffinit_core.errors import ConfigError, DataError
from ffinit_core.io.csvtable import require_file
from ffinit_core.types import EUROC_IMU_NOISE, TUMVI_IMU_NOISE, Calibration, ImuNoise

DISTORTION_NAMES = {
    "radtan": "pinhole-radtan",
    "radial-tangential": "pinhole-radtan",
    "radial_tangential": "pinhole-radtan",
    "plumb_bob": "pinhole-radtan",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
    "kannala-brandt": "equidistant",
    "kannala_brandt": "equidistant",
    "kb4": "equidistant",
    "none": "pinhole",
}
_NOISE_KEYS = {
    "gyroscope_noise_density": "gyro_noise",
    "gyroscope_random_walk": "gyro_walk",
    "accelerometer_noise_density": "accel_noise",
    "accelerometer_random_walk": "accel_walk",
}


class _CalibLoader(yaml.SafeLoader):
    """SafeLoader that understands OpenCV's ``!!opencv-matrix`` nodes."""


def _shaped(data: object, rows: object, cols: object) -> np.ndarray:
    """data as a rows x cols float matrix; ValueError unless rows, cols are integers >= 0 (an
    empty distortion is 1 x 0) and data holds exactly rows * cols numbers (numpy would read a
    negative size as 'any')."""
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in (rows, cols)):
        raise ValueError(f"rows and cols as integers >= 0, found {rows!r}, {cols!r}")
    return np.asarray(data, dtype=np.float64).reshape(rows, cols)


def _opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> np.ndarray:
    m = loader.construct_mapping(node, deep=True)
    return _shaped(m["data"], m["rows"], m["cols"])


_CalibLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def load_yaml(path: Path | str, what: str) -> tuple[dict[str, Any], str]:
    """(mapping, raw text) of a YAML file of any flavour; OpenCV's ``%YAML:1.0`` is accepted."""
    path = require_file(Path(path), what)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, None, f"a readable text file ({what})", str(exc)) from None
    body = re.sub(r"\A%YAML[: ]1\.\d[^\n]*\n(---[^\n]*\n)?", "", text)
    try:
        data = yaml.load(body, Loader=_CalibLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        skipped = text.count("\n") - body.count("\n")  # header lines removed above
        line = None if mark is None else mark.line + 1 + skipped
        raise DataError(path, line, f"valid YAML ({what})", str(exc).splitlines()[0]) from None
    except (KeyError, ValueError, TypeError) as exc:
        raise DataError(path, None, "!!opencv-matrix with rows, cols, data", str(exc)) from None
    except RecursionError:
        raise DataError(path, None, f"YAML nested a few levels deep ({what})", "deeper") from None
    if not isinstance(data, dict):
        raise DataError(path, None, f"a YAML mapping ({what})", type(data).__name__)
    return data, text


def line_of(text: str, key: str) -> int | None:
    """1-based line of the first ``key:`` in a YAML text (for error messages)."""
    for i, line in enumerate(text.splitlines(), start=1):
        if re.match(rf"\s*-?\s*{re.escape(key)}\s*:", line):
            return i
    return None


def _matrix(node: dict, key: str, path: Path, text: str) -> np.ndarray:
    value = node[key]
    try:
        if isinstance(value, dict) and "data" in value:  # EuRoC: {cols, rows, data}
            value = _shaped(value["data"], value.get("rows", 4), value.get("cols", 4))
        T = np.asarray(value, dtype=np.float64).reshape(4, 4)
    except (ValueError, TypeError):
        raise DataError(path, line_of(text, key), f"{key} as a 4x4 matrix") from None
    if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise DataError(path, line_of(text, key), f"{key} as a finite 4x4 rigid transform")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise DataError(path, line_of(text, key), f"{key} with a rotation block (R R^T = I)")
    return T


def positive_number(node: dict, key: str, default: float, path: Path, text: str) -> float:
    """node[key] (default when absent) as a positive finite float, else DataError at its line."""
    value = node.get(key, default)
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if isinstance(value, bool) or not (np.isfinite(number) and number > 0):
        raise DataError(path, line_of(text, key), f"{key} as a positive number", repr(value))
    return number


def _pixels(value: object) -> int:
    """An image side in pixels: a positive integer (not a bool, not 752.7)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        raise ValueError(f"{value!r} (not a whole number of pixels)")
    if value <= 0:
        raise ValueError(f"{value!r} (not a positive number of pixels)")
    return int(value)


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def parse_camera(node: dict, path: Path, text: str) -> CameraModel:
    """CameraModel from a camera mapping of any flavour (keys named in the module doc)."""
    cam_model = str(node.get("camera_model", "pinhole")).lower()
    if cam_model != "pinhole":
        raise DataError(
            path,
            line_of(text, "camera_model"),
            "camera_model 'pinhole' (with radtan, equidistant or no distortion)",
            repr(cam_model),
        )
    dist_name = str(node.get("distortion_model", "none")).lower()
    if dist_name not in DISTORTION_NAMES:
        raise DataError(
            path,
            line_of(text, "distortion_model"),
            f"distortion_model one of {sorted(DISTORTION_NAMES)}",
            repr(dist_name),
        )
    if "intrinsics" in node:
        intr = node["intrinsics"]
    elif "camera_matrix" in node:
        try:
            Km = np.asarray(node["camera_matrix"], dtype=np.float64).reshape(3, 3)
        except (TypeError, ValueError):
            raise DataError(
                path, line_of(text, "camera_matrix"), "camera_matrix as a numeric 3x3 matrix"
            ) from None
        intr = [Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]]
    else:
        raise DataError(path, None, "intrinsics [fx, fy, cx, cy] or camera_matrix", "neither")
    dist = None
    dist_key = "distortion_coefficients"
    for key in ("distortion_coefficients", "distortion_coeffs", "D"):
        if key in node:
            try:
                dist = np.asarray(node[key], dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise DataError(
                    path, line_of(text, key), f"{key} as a list of numbers", repr(node[key])
                ) from None
            dist_key = key
            break
    if dist is None:
        dist = np.zeros(0)
    if DISTORTION_NAMES[dist_name] == "pinhole-radtan" and dist.size == 5:
        dist = dist[:4]  # OpenCV plumb_bob k3: accepted only when it is zero (checked below)
        if float(np.asarray(node.get("distortion_coefficients", [0] * 5)).ravel()[4]) != 0:
            raise DataError(
                path, line_of(text, "distortion_coefficients"), "radtan k1 k2 p1 p2 (k3 = 0)"
            )
    if "resolution" in node:
        res = node["resolution"]
    elif "image_width" in node and "image_height" in node:
        res = [node["image_width"], node["image_height"]]
    else:
        raise DataError(path, None, "resolution [width, height] or image_width/image_height")
    try:
        if isinstance(res, str | bytes | dict) or len(res) != 2:
            raise ValueError(f"{res!r} (not [width, height])")
        width, height = _pixels(res[0]), _pixels(res[1])
        return CameraModel(DISTORTION_NAMES[dist_name], width, height, intr, dist)
    except ConfigError as exc:
        field_name = exc.name.split(".")[-1]
        key = {"distortion": dist_key, "intrinsics": "intrinsics"}.get(field_name, "resolution")
        line = line_of(text, key)
        raise DataError(path, line, exc.expected, repr(exc.value)) from None
    except (TypeError, ValueError, IndexError) as exc:
        line = line_of(text, "resolution") or line_of(text, "image_width")
        raise DataError(path, line, "a numeric resolution and intrinsics", str(exc)) from None


def camera_to_imu(node: dict, path: Path, text: str) -> tuple[np.ndarray, str]:
    """(T_I_C, which key and direction) from a camera mapping."""
    for key in ("T_BS", "T_I_C", "T_imu_cam"):
        if key in node:
            return _matrix(node, key, path, text), f"{key} (camera -> IMU), used as is"
    for key in ("T_cam_imu", "T_C_I"):
        if key in node:
            T = _matrix(node, key, path, text)
            return invert_T(T), f"{key} (IMU -> camera), inverted to T_I_C"
    raise DataError(path, None, "a camera-IMU transform: T_BS, T_I_C, T_imu_cam or T_cam_imu")


def parse_noise(data: dict, text: str, path: Path | str | None = None) -> ImuNoise | None:
    """IMU noise densities from Kalibr/EuRoC keys, or from a comment naming them (TUM-VI
    camchain), or None when the file has none. A value that is not a number raises
    DataError naming ``path`` and the key's line."""
    vals: dict[str, float] = {}
    for key, field_name in _NOISE_KEYS.items():
        m = None if key in data else re.search(rf"{key}\s*[:=]?\s*([-+0-9.eE]+)", text)
        if key not in data and m is None:
            continue
        value = data[key] if key in data else m.group(1)
        vals[field_name] = positive_number({key: value}, key, 0.0, Path(path or "<yaml>"), text)
    if len(vals) != 4:
        return None
    where = Path(path or "<yaml>")
    key = "rate_hz" if "rate_hz" in data else "update_rate"
    if key not in data:
        m = re.search(r"update_rate\s*[:=]?\s*([0-9.]+)", text)
        data = {key: m.group(1) if m else 200.0}
    rate = positive_number(data, key, 200.0, where, text)
    return ImuNoise(rate_hz=rate, **vals)


def read_camchain(path: Path | str, cam: str = "cam0") -> Calibration:
    """Calibration from a Kalibr camchain-imucam YAML (noise from its comment if present,
    else the TUM-VI densities)."""
    path = Path(path)
    data, text = load_yaml(path, "Kalibr camchain-imucam calibration")
    if cam not in data or not isinstance(data[cam], dict):
        raise DataError(path, None, f"a '{cam}:' camera entry", f"keys {sorted(data)}")
    node = data[cam]
    camera = parse_camera(node, path, text)
    T_I_C, how = camera_to_imu(node, path, text)
    noise = parse_noise(data, text, path)
    noise_src = "noise from the file"
    if noise is None:
        noise, noise_src = TUMVI_IMU_NOISE, "TUM-VI default noise"
    rate = positive_number(node, "rate_hz", 20.0, path, text)
    return Calibration(camera, T_I_C, noise, f"{path}: Kalibr {cam}.{how}; {noise_src}", rate)


def read_sensor_yaml(path: Path | str, imu_yaml: Path | str | None = None) -> Calibration:
    """Calibration from an EuRoC / OpenCV cam0 ``sensor.yaml`` and optionally imu0's."""
    path = Path(path)
    data, text = load_yaml(path, "camera sensor.yaml")
    camera = parse_camera(data, path, text)
    T_B_C, how = camera_to_imu(data, path, text)
    source = f"{path}: {how}"
    noise = None
    T_I_C = T_B_C
    if imu_yaml is not None and Path(imu_yaml).is_file():
        idata, itext = load_yaml(imu_yaml, "IMU sensor.yaml")
        noise = parse_noise(idata, itext, imu_yaml)
        if "T_BS" in idata:
            T_B_I = _matrix(idata, "T_BS", Path(imu_yaml), itext)
            T_I_C = invert_T(T_B_I) @ T_B_C
            if not np.allclose(T_B_I, np.eye(4)):
                source += f"; composed with inverse of {imu_yaml} T_BS"
    noise_src = f"noise from {imu_yaml}"
    if noise is None:
        radtan = camera.model == "pinhole-radtan"
        noise = EUROC_IMU_NOISE if radtan else TUMVI_IMU_NOISE
        noise_src = ("EuRoC" if radtan else "TUM-VI") + " default noise"
    rate = positive_number(data, "rate_hz", 20.0, path, text)
    return Calibration(camera, T_I_C, noise, f"{source}; {noise_src}", rate)


def read_calibration(path: Path | str, imu_yaml: Path | str | None = None) -> Calibration:
    """Any flavour: a file with a ``cam0:`` entry is a Kalibr camchain, else a sensor file."""
    data, _ = load_yaml(path, "calibration")
    if "cam0" in data:
        return read_camchain(path)
    return read_sensor_yaml(path, imu_yaml)
