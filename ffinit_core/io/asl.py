"""Reader of ASL (EuRoC / TUM-VI export) folders: one reader for real and synthetic data.

Layout (DESIGN.md §4)::

    <seq>/spec.yaml                    optional: synthetic sequence (simulator spec)
    <seq>/camchain-imucam.yaml         optional: Kalibr calibration (TUM-VI)
    <seq>/dso/camchain.yaml            optional: the same, where TUM-VI exports keep it
    <seq>/mav0/cam0/data.csv + data/   timestamps and image files (loaded lazily)
    <seq>/mav0/cam0/sensor.yaml        EuRoC calibration (T_BS, intrinsics, distortion)
    <seq>/mav0/depth0/data.csv + data/ optional: 16-bit depth PNGs (synthetic)
    <seq>/mav0/imu0/data.csv           t, w xyz, a xyz
    <seq>/mav0/imu0/sensor.yaml        optional: noise densities
    <seq>/mav0/state_groundtruth_estimate0/data.csv  17 columns, or
    <seq>/mav0/mocap0/data.csv         8 columns (TUM-VI: the IMU pose)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ffinit_core.camera import CameraModel
from ffinit_core.errors import DataError
from ffinit_core.io.calib import load_yaml, read_calibration, read_camchain, read_sensor_yaml
from ffinit_core.io.csvtable import read_csv_table
from ffinit_core.io.groundtruth import read_groundtruth_csv
from ffinit_core.io.imu_limits import check_imu_range
from ffinit_core.types import Calibration, CameraFrames, ImuData, Sequence

DATASETS = ("tumvi", "euroc")


def find_mav0(path: Path | str) -> Path:
    """The mav0 folder of path (path itself when it is one)."""
    path = Path(path).expanduser()
    if path.name == "mav0" and path.is_dir():
        return path
    if (path / "mav0").is_dir():
        return path / "mav0"
    raise DataError(path, None, "a folder holding mav0/ (ASL layout) or a mav0 folder")


def infer_dataset(camera: CameraModel, spec: dict[str, Any] | None) -> str:
    """tumvi for a 512/1024 equidistant cam0, euroc for a 752x480 radtan cam0, else the
    spec's rig, else tumvi."""
    size = (camera.width, camera.height)
    if camera.model == "equidistant" and size in ((512, 512), (1024, 1024)):
        return "tumvi"
    if camera.model == "pinhole-radtan" and size == (752, 480):
        return "euroc"
    rig = (spec or {}).get("rig")
    if isinstance(rig, dict):
        rig = rig.get("name", rig.get("dataset"))
    return str(rig) if rig in DATASETS else "tumvi"


def check_sequence_spec(spec: dict[str, Any], path: Path) -> None:
    """The fields of a rendered sequence's spec.yaml that readers use: the name, the rig and
    the image section (the emulator reads the sensor-noise model from it). The simulator's
    full check is sim.spec.normalize_spec; io does not import sim."""

    def bad(key: str, expected: str) -> DataError:
        return DataError(path, line_of_key(path, key), f"{key} {expected}", repr(spec.get(key)))

    if "name" in spec and not isinstance(spec["name"], str | int | float):
        raise bad("name", "as a text")
    if "rig" in spec and not isinstance(spec["rig"], str):
        raise bad("rig", "as a rig name (tumvi, euroc, d455)")
    image = spec.get("image")
    if image is None:
        return
    if not isinstance(image, dict):
        raise bad("image", "as a mapping (the image formation)")
    if image.get("noise"):
        for key, low in (("electrons_per_dn", 0.0), ("read_noise_dn", -1.0)):
            value = image.get(key)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not (ok and np.isfinite(value) and value > low and not (low == 0 and value == 0)):
                sign = "positive" if low == 0 else "non-negative"
                raise DataError(
                    path, line_of_key(path, key), f"image.{key} as a {sign} number", repr(value)
                )


def line_of_key(path: Path, key: str) -> int | None:
    from ffinit_core.io.calib import line_of

    try:
        return line_of(path.read_text(), key)
    except (OSError, UnicodeDecodeError):
        return None


def read_frames(folder: Path, what: str) -> CameraFrames:
    """Timestamps and file paths of <folder>/data.csv, every file checked to exist."""
    table = read_csv_table(folder / "data.csv", 2, f"{what}: timestamp, file name", True)
    data_dir = folder / "data"
    paths = [data_dir / name for name in table.strings or []]
    for p, line in zip(paths, table.lines, strict=True):
        if not p.is_file():
            raise DataError(folder / "data.csv", int(line), f"an existing file {p}", "missing")
    return CameraFrames(table.t_ns, paths)


def read_imu(path: Path) -> ImuData:
    """imu0/data.csv: t [ns], w xyz [rad/s], a xyz [m/s^2]; values no IMU can report are
    refused with their line (ffinit_core/io/imu_limits.py)."""
    table = read_csv_table(path, 7, "IMU: t, w xyz, a xyz")
    gyro, accel = table.values[:, 0:3].copy(), table.values[:, 3:6].copy()
    check_imu_range(table.path, gyro, accel, table.lines)
    return ImuData(table.t_ns, gyro, accel)


def _calibration_file(mav0: Path, camchain: Path | str | None) -> Path:
    """The file the camera calibration is read from (see read_sequence)."""
    kalibr = [mav0.parent / "camchain-imucam.yaml", mav0.parent / "dso" / "camchain.yaml"]
    if camchain is not None:
        return Path(camchain)
    return next((p for p in kalibr if p.is_file()), mav0 / "cam0" / "sensor.yaml")


def _check_image_size(frames: CameraFrames, camera: CameraModel, calib_file: Path) -> None:
    """The calibration's resolution against the first image (one decode): a calibration of
    another camera is refused here, naming both files and sizes (it used to reach every
    attempt as obs.missing_image). An unreadable first image is left to the attempts."""
    import cv2

    if len(frames.image_paths) == 0:
        return
    first = Path(frames.image_paths[0])
    img = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
    if img is None or img.shape[:2] == (camera.height, camera.width):
        return
    raise DataError(
        calib_file,
        None,
        f"the resolution of the images, {img.shape[1]}x{img.shape[0]} px ({first})",
        f"{camera.width}x{camera.height}",
    )


def _calibration(mav0: Path, camchain: Path | str | None) -> Calibration:
    imu_yaml = mav0 / "imu0" / "sensor.yaml"
    kalibr = [mav0.parent / "camchain-imucam.yaml", mav0.parent / "dso" / "camchain.yaml"]
    if camchain is not None:
        calib = read_calibration(camchain, imu_yaml)
    elif any(p.is_file() for p in kalibr):
        calib = read_camchain(next(p for p in kalibr if p.is_file()))
    elif (mav0 / "cam0" / "sensor.yaml").is_file():
        return read_sensor_yaml(mav0 / "cam0" / "sensor.yaml", imu_yaml)
    else:
        raise DataError(
            mav0 / "cam0" / "sensor.yaml",
            None,
            "a calibration: cam0/sensor.yaml or camchain-imucam.yaml beside mav0",
            "neither",
        )
    if imu_yaml.is_file():  # the dataset's own IMU noise wins over a camchain comment
        from ffinit_core.io.calib import parse_noise

        noise = parse_noise(*load_yaml(imu_yaml, "IMU sensor.yaml"), imu_yaml)
        if noise is not None:
            calib.imu_noise = noise
            calib.source += f"; noise from {imu_yaml}"
    return calib


def read_sequence(path: Path | str, camchain: Path | str | None = None) -> Sequence:
    """Load an ASL folder (a folder holding mav0/, or mav0 itself) as a Sequence.

    Images and depth stay on disk (CameraFrames loads them on demand). The calibration comes
    from camchain when given, else camchain-imucam.yaml (or dso/camchain.yaml) beside mav0,
    else cam0/sensor.yaml.
    A spec.yaml beside mav0 marks a synthetic sequence.
    """
    mav0 = find_mav0(path)
    root = mav0.parent
    spec: dict[str, Any] | None = None
    if (root / "spec.yaml").is_file():
        spec, _ = load_yaml(root / "spec.yaml", "simulator spec")
        check_sequence_spec(spec, root / "spec.yaml")
    calib = _calibration(mav0, camchain)
    frames = read_frames(mav0 / "cam0", "cam0")
    depth_dir = mav0 / "depth0"
    if (depth_dir / "data.csv").is_file():
        depth = read_frames(depth_dir, "depth0")
        if not np.array_equal(depth.t_ns, frames.t_ns):
            raise DataError(
                depth_dir / "data.csv", None, "the same timestamps as cam0/data.csv", "others"
            )
        frames.depth_paths = depth.image_paths
    frames.image_size = (calib.camera.width, calib.camera.height)
    _check_image_size(frames, calib.camera, _calibration_file(mav0, camchain))
    imu = read_imu(mav0 / "imu0" / "data.csv")
    gt = None
    for sub in ("state_groundtruth_estimate0", "mocap0"):
        if (mav0 / sub / "data.csv").is_file():
            gt = read_groundtruth_csv(mav0 / sub / "data.csv")
            break
    # A rendered sample lives in sample_data/<name>/render/: its spec knows the real name.
    name = str(spec["name"]) if spec and spec.get("name") else root.name
    return Sequence(
        name=name,
        root=root,
        dataset=infer_dataset(calib.camera, spec),
        calib=calib,
        imu=imu,
        frames=frames,
        gt=gt,
        synthetic=spec is not None,
        spec=spec,
    )
