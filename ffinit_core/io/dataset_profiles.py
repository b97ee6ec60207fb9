"""What real EuRoC and TUM-VI folders need beyond the reader: rig facts, ground-truth frame,
and a check that the calibration belongs to the images.

Thresholds come from ``InitConfig.for_dataset`` and model grids from ``camera``; this module
adds the dataset facts a real folder is checked against:

- **Ground truth frame.** EuRoC's ``state_groundtruth_estimate0`` is the pose of the body,
  which *is* the IMU (imu0's ``T_BS`` is the identity); TUM-VI's ``mocap0`` is already the
  IMU pose (the dataset applied the marker-to-IMU hand-eye calibration). Both need T_I_M = I;
  a trajectory of another frame M (e.g. EuRoC's raw Vicon marker) is brought to the IMU with
  ``gt_to_imu(gt, T_M_I)`` and the marker-to-IMU transform of its sensor.yaml.
- **Calibration vs images.** A camchain of the 512 rig used with the 1024 export (or an
  EuRoC sensor.yaml beside TUM-VI images) reads fine and gives nonsense: the first image's
  size must be the calibration's, and the error names both files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.types import GroundTruth, Sequence


@dataclass(frozen=True)
class DatasetProfile:
    """Facts of one dataset's cam0 / IMU rig and its ground truth."""

    name: str
    camera_models: tuple[str, ...]
    image_sizes: tuple[tuple[int, int], ...]  # (width, height)
    camera_rate_hz: float
    imu_rate_hz: float
    gt_folders: tuple[str, ...]  # in the reader's order of preference
    gt_frame: str  # the frame the ground-truth poses are of


DATASET_PROFILES: dict[str, DatasetProfile] = {
    "euroc": DatasetProfile(
        "euroc",
        ("pinhole-radtan",),
        ((752, 480),),
        20.0,
        200.0,
        ("state_groundtruth_estimate0",),
        "imu (EuRoC body = imu0, T_BS = I)",
    ),
    "tumvi": DatasetProfile(
        "tumvi",
        ("equidistant",),
        ((512, 512), (1024, 1024)),
        20.0,
        200.0,
        ("mocap0",),
        "imu (TUM-VI mocap0 is the IMU pose after hand-eye calibration)",
    ),
}


def check_calibration_matches_images(sequence: Sequence) -> None:
    """DataError naming the first image and the calibration when their sizes differ."""
    if len(sequence.frames) == 0:
        raise DataError(sequence.root, None, "at least one cam0 image")
    img = sequence.frames.load_image(0)
    cam = sequence.calib.camera
    h, w = img.shape[:2]
    if (w, h) != (cam.width, cam.height):
        raise DataError(
            sequence.frames.image_paths[0],
            None,
            f"an image of {cam.width}x{cam.height} px as the calibration "
            f"({sequence.calib.source or 'calibration'}) says",
            f"{w}x{h} px",
        )


def check_sequence(sequence: Sequence) -> list[str]:
    """Soft checks of a real sequence against its dataset's facts; one sentence per finding.

    Hard errors (calibration vs images) raise; unusual but usable facts are returned.
    """
    check_calibration_matches_images(sequence)
    notes: list[str] = []
    prof = DATASET_PROFILES.get(sequence.dataset)
    if prof is None:
        return [f"dataset {sequence.dataset!r} has no profile: thresholds are the tumvi ones"]
    cam = sequence.calib.camera
    if cam.model not in prof.camera_models:
        notes.append(f"cam0 model {cam.model} is not the {prof.name} rig's {prof.camera_models}")
    if (cam.width, cam.height) not in prof.image_sizes:
        notes.append(
            f"cam0 size {cam.width}x{cam.height} is not one of {prof.name}'s {prof.image_sizes}"
        )
    for what, t, rate in (
        ("camera", sequence.frames.t_ns, prof.camera_rate_hz),
        ("IMU", sequence.imu.t_ns, prof.imu_rate_hz),
    ):
        if len(t) > 2:
            hz = 1e9 / float(np.median(np.diff(t)))
            if abs(hz - rate) > 0.1 * rate:
                notes.append(f"{what} rate {hz:.1f} Hz, the {prof.name} rig runs at {rate:.0f} Hz")
    if sequence.gt is None:
        notes.append(f"no ground truth ({' or '.join(prof.gt_folders)}): errors cannot be scored")
    return notes


def gt_to_imu(gt: GroundTruth, T_M_I: np.ndarray) -> GroundTruth:
    """A ground truth of frame M (poses T_G_M) -> of the IMU: T_G_I = T_G_M T_M_I.

    Velocity (when present) gains the lever-arm term w x (R_G_M p_M_I), with w the angular
    rate from the orientation's finite differences; biases are kept.
    """
    T_M_I = np.asarray(T_M_I, dtype=np.float64)
    R_G_M = Rotation.from_quat(gt.q_G_I)
    R_M_I, p_M_I = T_M_I[:3, :3], T_M_I[:3, 3]
    lever = R_G_M.apply(p_M_I)
    p = gt.p_G_I + lever
    q = (R_G_M * Rotation.from_matrix(R_M_I)).as_quat()
    v = None
    if gt.v_G_I is not None:
        t = (gt.t_ns - gt.t_ns[0]) / 1e9
        rotvec = (R_G_M[1:] * R_G_M[:-1].inv()).as_rotvec() / np.diff(t)[:, None]
        w_G = np.vstack([rotvec, rotvec[-1:]])
        v = gt.v_G_I + np.cross(w_G, lever)
    return GroundTruth(gt.t_ns.copy(), p, q, v, gt.b_g, gt.b_a)
