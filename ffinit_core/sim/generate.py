"""Generate a synthetic sequence from a spec, in the EuRoC ASL layout plus depth0/.

The spec is described in ffinit_core.sim.spec. Output (out_dir/): mav0/{cam0,depth0}/data.csv
+ data/<t_ns>.png, imu0/data.csv, state_groundtruth_estimate0/data.csv (17 columns, at the
IMU times), sensor.yaml files in the EuRoC format, and spec.yaml (the normalized spec)
beside mav0; with image formation on (spec ``image.enabled``), mav0/cam0/image_formation.csv
holds each frame's exposure, gain and image motion (sim/imaging.py). The same spec gives the
same bytes. Camera frames are at the rig's rate: at 20 Hz exactly on every 10th IMU sample
(200 Hz), at other rates on the nearest nanosecond of k / rate. Frame times are mid-exposure.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ffinit_core.errors import ConfigError
from ffinit_core.io.groundtruth import read_groundtruth_csv
from ffinit_core.io.world_calibration import WORLD_CALIBRATION_FILE
from ffinit_core.sim.imaging import RECORD_FILE, FrameRecord, ImageFormation, format_records
from ffinit_core.sim.imu_synth import SynthImu, groundtruth_biases, synthesize_imu
from ffinit_core.sim.render import Renderer
from ffinit_core.sim.rigs import Rig, get_rig
from ffinit_core.sim.scene import SceneParams, Texture, build_scene
from ffinit_core.sim.spec import load_spec, normalize_spec
from ffinit_core.sim.spline import SE3Spline
from ffinit_core.sim.trajectory import figure_eight, handheld, replay
from ffinit_core.sim.writer import (
    camera_yaml,
    fmt_rows,
    imu_yaml,
    swap_into_place,
    world_calibration_yaml,
    write_frames,
)
from ffinit_core.world import REGISTRY

__all__ = ["generate", "load_spec", "normalize_spec", "spec_imu", "spec_imu_variants"]

#: Time of the first sample of handheld sequences (ns): any fixed epoch works.
HANDHELD_T0_NS = 1_700_000_000_000_000_000
IMU_DT_NS = 5_000_000  # 200 Hz


def _gt_path(spec: dict[str, Any], base_dir: Path | None) -> Path:
    gt = Path(spec["trajectory"]["gt_file"])
    return gt if gt.is_absolute() or base_dir is None else base_dir / gt


def _trajectory(spec: dict[str, Any], rig: Rig, base_dir: Path | None) -> tuple[SE3Spline, int]:
    """The T_G_I spline and the time (ns) of its t = 0."""
    traj = spec["trajectory"]
    if traj["type"] == "handheld":
        return handheld(spec["seeds"]["motion"], spec["duration_s"], rig.T_I_C[:3, :3]), (
            HANDHELD_T0_NS
        )
    if traj["type"] == "figure_eight":
        spl = figure_eight(
            spec["seeds"]["motion"], spec["duration_s"], rig.T_I_C[:3, :3],
            tuple(traj["size_m"]), traj["period_s"], traj["pitch_deg"], traj["yaw_amp_deg"],
        )  # fmt: skip
        return spl, HANDHELD_T0_NS
    gt = _gt_path(spec, base_dir)
    spl = replay(gt, traj["start_s"], spec["duration_s"])
    t_first = int(read_groundtruth_csv(gt).t_ns[0])
    # Anchor on the real clock (rounded to the IMU period) so a twin lines up with its source.
    t0 = t_first + int(round(traj["start_s"] * 1e9 / IMU_DT_NS)) * IMU_DT_NS
    return spl, t0


def _timeline(
    spec: dict[str, Any], rig: Rig, base_dir: Path | str | None
) -> tuple[SE3Spline, int, np.ndarray]:
    """The motion spline, its t = 0 (ns) and the IMU sample times of the sequence."""
    spline, t0_ns = _trajectory(spec, rig, Path(base_dir) if base_dir is not None else None)
    n_imu = int(round(spec["duration_s"] * rig.imu_rate_hz)) + 1
    return spline, t0_ns, t0_ns + np.arange(n_imu, dtype=np.int64) * IMU_DT_NS


def world_value(spec: dict[str, Any], name: str) -> Any:
    """A registry parameter's value for a normalized spec: its override, else the default of
    the spec's rig and scene."""
    if name in spec["world"]:
        return spec["world"][name]
    return REGISTRY.value(name, {"rig": spec["rig"], "scene": spec["scene"]})


def make_rig(spec: dict[str, Any]) -> Rig:
    """The spec's rig: the registry's, with the spec's overrides and calibration error."""
    return get_rig(spec["rig"], spec["world"], spec["calib_error"])


def _biases(spec: dict[str, Any], t_imu: np.ndarray, base_dir: Path | None):
    """The true biases before the walk (module imu_synth): the replayed file's when the rig
    takes them from its ground truth and the file has them, else the registry's constants;
    a bias the spec's ``world`` sets is that constant either way (the regime map's sweep of
    a bias on a EuRoC twin would otherwise change nothing)."""
    if not spec["imu"]["initial_bias"]:
        return None, None
    from_gt: dict[str, np.ndarray] = {}
    if spec["trajectory"]["type"] == "replay" and world_value(spec, "imu.bias_from_groundtruth"):
        gt = read_groundtruth_csv(_gt_path(spec, base_dir))
        if gt.b_g is not None and gt.b_a is not None:
            from_gt = {"imu.gyro_bias": groundtruth_biases(gt.t_ns, gt.b_g, t_imu),
                       "imu.accel_bias": groundtruth_biases(gt.t_ns, gt.b_a, t_imu)}  # fmt: skip

    def bias(name: str) -> np.ndarray:
        if name in spec["world"] or name not in from_gt:
            return np.array(world_value(spec, name), float)
        return from_gt[name]

    return bias("imu.gyro_bias"), bias("imu.accel_bias")


def _synthesize(
    spec: dict[str, Any], rig: Rig, spline: SE3Spline, t0_ns: int, t_imu: np.ndarray,
    base_dir: Path | None = None,
) -> SynthImu:  # fmt: skip
    imu = spec["imu"]
    b_g, b_a = _biases(spec, t_imu, base_dir)
    return synthesize_imu(
        spline, t_imu, t0_ns, rig.imu_noise, spec["seeds"]["imu"], imu["noise"], b_g, b_a,
        imu["bias_walk"],
    )  # fmt: skip


def make_scene(spec: dict[str, Any], lo: np.ndarray, hi: np.ndarray):
    """The spec's scene around the box [lo, hi], its texture and contrast the registry's."""
    w = spec["world"]
    texture = Texture(
        float(world_value(spec, "texture.slope")),
        float(world_value(spec, "texture.min_wavelength_m")),
        float(world_value(spec, "texture.max_wavelength_m")),
        float(world_value(spec, "texture.edge_mix")),
    )
    params = SceneParams(
        texture, w.get("texture.contrast"), float(world_value(spec, "scene.room_margin_m")),
        float(world_value(spec, "scene.clearance_m")), float(world_value(spec, "scene.sky_level")),
        w.get("scene.tile_m"),
    )  # fmt: skip
    return build_scene(spec["scene"], lo, hi, spec["seeds"]["scene"], params)


def _scene_box(spec: dict[str, Any], p_G_I, p_G_C, base_dir: Path | None):
    """The box the scene is built around: the rendered motion, or for a replay with
    scene_span_s the file's motion over that span from start_s."""
    both = np.concatenate([p_G_I, p_G_C])
    lo, hi = both.min(0), both.max(0)
    traj = spec["trajectory"]
    if traj["type"] == "replay" and "scene_span_s" in traj:
        gt = read_groundtruth_csv(_gt_path(spec, base_dir))
        t = (gt.t_ns - gt.t_ns[0]) / 1e9
        keep = (t >= traj["start_s"]) & (t <= traj["start_s"] + traj["scene_span_s"])
        span = np.asarray(gt.p_G_I)[keep]
        if span.size:
            lo, hi = np.minimum(lo, span.min(0)), np.maximum(hi, span.max(0))
    return lo, hi


def camera_times(rig: Rig, t_imu: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Frame times [ns] of the sequence and, when every frame is on an IMU sample (the
    camera rate divides the IMU rate), their IMU sample indices (else None)."""
    every = rig.imu_rate_hz / rig.camera_rate_hz
    if abs(every - round(every)) < 1e-9:
        idx = np.arange(0, t_imu.shape[0], int(round(every)))
        return t_imu[idx], idx
    period_ns = 1e9 / rig.camera_rate_hz
    n = int(np.floor((t_imu[-1] - t_imu[0]) / period_ns + 1e-9)) + 1
    return t_imu[0] + np.rint(np.arange(n) * period_ns).astype(np.int64), None


def spec_imu(spec: dict[str, Any], base_dir: Path | str | None = None) -> SynthImu:
    """The IMU of a spec's sequence without rendering it (same samples as generate()).

    With the imu flags changed it gives variants of a rendered sequence that share its
    images: e.g. the same biases without noise, to tell apart what noise and biases cost.
    """
    spec = normalize_spec(spec)
    rig = make_rig(spec)
    spline, t0_ns, t_imu = _timeline(spec, rig, base_dir)
    return _synthesize(spec, rig, spline, t0_ns, t_imu, _base(base_dir))


def _base(base_dir: Path | str | None) -> Path | None:
    return Path(base_dir) if base_dir is not None else None


def spec_imu_variants(
    spec: dict[str, Any], imu_flags: list[dict[str, Any]], base_dir: Path | str | None = None
) -> list[SynthImu]:
    """spec_imu for several settings of the spec's imu flags, the motion built once (a replayed
    trajectory's spline fit is the expensive part)."""
    spec = normalize_spec(spec)
    rig = make_rig(spec)
    spline, t0_ns, t_imu = _timeline(spec, rig, base_dir)
    out = []
    for flags in imu_flags:
        variant = {**spec, "imu": {**spec["imu"], **flags}}
        out.append(_synthesize(variant, rig, spline, t0_ns, t_imu, _base(base_dir)))
    return out


def generate(
    spec: dict[str, Any],
    out_dir: Path | str,
    base_dir: Path | str | None = None,
    progress: bool | Callable[[int, int], None] = False,
    workers: int = 1,
) -> Path:
    """Render the sequence of spec into out_dir (replaced atomically); returns out_dir.

    base_dir: where a relative trajectory.gt_file is looked up (default: the working dir).
    progress: True for a tqdm bar, or a callback (done, total) per frame.
    workers: PNG-encoding threads beside the renderer (0: inline); the output does not
        depend on it.
    """
    spec = normalize_spec(spec)
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()) and not (out_dir / "spec.yaml").exists():
        raise ConfigError(
            "out", str(out_dir), "a new or empty folder, or an earlier ffinit-sim output"
        )
    rig = make_rig(spec)
    base = _base(base_dir)
    spline, t0_ns, t_imu = _timeline(spec, rig, base_dir)
    t_s = (t_imu - t0_ns) / 1e9
    sim = _synthesize(spec, rig, spline, t0_ns, t_imu, base)
    R_G_I = spline.rotation(t_s)
    p_G_I = spline.position(t_s)
    v_G_I = spline.velocity(t_s)
    # The world renders the true calibration (the nominal one without calibration error).
    R_I_C, p_I_C = rig.true_T_I_C[:3, :3], rig.true_T_I_C[:3, 3]
    p_G_C = p_G_I + R_G_I.apply(p_I_C)
    scene = make_scene(spec, *_scene_box(spec, p_G_I, p_G_C, base))
    renderer = Renderer(rig.true_camera, scene)
    t_cam, cam_idx = camera_times(rig, t_imu)
    if rig.time_offset_s != 0.0:
        cam_idx = None  # exposures are off the IMU samples
    offset = rig.time_offset_s

    def pose_at(t: float) -> tuple[np.ndarray, np.ndarray]:
        """Camera pose (R_G_C, p_G_C) at t [s after t0] from the spline."""
        R = spline.rotation([t]).as_matrix()[0]
        return R @ R_I_C, spline.position([t])[0] + R @ p_I_C

    imaging = None
    if spec["image"]["enabled"]:
        imaging = ImageFormation(spec["image"], renderer, pose_at, spec["seeds"]["image"])
    records: list[FrameRecord] = []

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        mav0 = tmp / "mav0"

        bar = None
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=len(t_cam), desc=f"render {spec['name']}", unit="frame")
        done = [0]

        def tick() -> None:
            done[0] += 1
            if bar is not None:
                bar.update(1)
            elif callable(progress):
                progress(done[0], len(t_cam))

        def render(i: int) -> tuple[np.ndarray, np.ndarray]:
            if imaging is not None:  # frames come in order (auto exposure)
                img, depth, record = imaging.frame(i, (int(t_cam[i]) - t0_ns) / 1e9 + offset)
                records.append(record)
                return img, depth
            if cam_idx is not None:  # on IMU samples: the poses computed above
                k = cam_idx[i]
                return renderer.render(R_G_I[k].as_matrix() @ R_I_C, p_G_C[k])
            return renderer.render(*pose_at((int(t_cam[i]) - t0_ns) / 1e9 + offset))

        try:
            write_frames(mav0, t_cam, render, workers, tick)
        finally:
            if bar is not None:
                bar.close()
        if imaging is not None:
            (mav0 / "cam0" / RECORD_FILE).write_text(format_records(t_cam, records))
        imu_dir = mav0 / "imu0"
        imu_dir.mkdir()
        (imu_dir / "data.csv").write_text(
            "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
            "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
            + fmt_rows(t_imu, np.concatenate([sim.imu.gyro, sim.imu.accel], axis=1))
        )
        (imu_dir / "sensor.yaml").write_text(imu_yaml(rig))
        cam_yaml = camera_yaml(rig, f"synthetic cam0 ({rig.source})")
        (mav0 / "cam0" / "sensor.yaml").write_text(cam_yaml)
        (mav0 / "depth0" / "sensor.yaml").write_text(
            cam_yaml.replace("sensor_type: camera", "sensor_type: depth")
        )
        if rig.calib_error:  # the truth beside the nominal sensor.yaml (io/world_calibration)
            (mav0 / "cam0" / WORLD_CALIBRATION_FILE).write_text(world_calibration_yaml(rig))
        gt_dir = mav0 / "state_groundtruth_estimate0"
        gt_dir.mkdir()
        q = R_G_I.as_quat()  # x, y, z, w
        # One hemisphere along the trajectory, so readers may interpolate componentwise.
        flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0))
        q[1:] *= flip[:, None]
        gt = np.concatenate([p_G_I, q[:, 3:], q[:, :3], v_G_I, sim.b_g, sim.b_a], axis=1)
        (gt_dir / "data.csv").write_text(
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
            "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
            "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
            "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n" + fmt_rows(t_imu, gt)
        )
        (mav0 / "body.yaml").write_text("comment: synthetic body frame = imu0\n")
        (tmp / "spec.yaml").write_text(
            "# Synthetic sequence written by ffinit-sim from this spec.\n"
            + yaml.safe_dump(spec, sort_keys=True)
        )
        os.chmod(tmp, 0o755)
        swap_into_place(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out_dir
