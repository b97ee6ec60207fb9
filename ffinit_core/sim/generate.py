"""Generate a synthetic sequence from a spec, in the EuRoC ASL layout plus depth0/.

Spec (dict or YAML), every key optional::

    name: room1         rig: tumvi | euroc       scene: room | lowtex | repetitive | outdoor
    duration_s: 3.0
    trajectory: {type: handheld, seed: 0} | {type: replay, gt_file: PATH, start_s: 0.0}
    imu: {noise: true, initial_bias: true, bias_walk: true}
    seeds: {motion: 0, imu: 0, scene: 0}

Output (out_dir/): mav0/{cam0,depth0}/data.csv + data/<t_ns>.png, imu0/data.csv,
state_groundtruth_estimate0/data.csv (17 columns, at the IMU times), sensor.yaml files in the
EuRoC format, and spec.yaml (the normalized spec) beside mav0. The same spec gives the same
bytes. Camera frames are at 20 Hz, exactly on IMU sample times (200 Hz).
"""

from __future__ import annotations

import copy
import os
import shutil
import tempfile
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ffinit_core.errors import ConfigError, DataError
from ffinit_core.io.groundtruth import read_groundtruth_csv
from ffinit_core.sim.imu_synth import synthesize_imu
from ffinit_core.sim.render import Renderer
from ffinit_core.sim.rigs import RIGS, Rig, get_rig
from ffinit_core.sim.scene import SCENES, build_scene
from ffinit_core.sim.spline import SE3Spline
from ffinit_core.sim.trajectory import handheld, replay

#: Time of the first sample of handheld sequences (ns): any fixed epoch works.
HANDHELD_T0_NS = 1_700_000_000_000_000_000
IMU_DT_NS = 5_000_000  # 200 Hz
CAM_EVERY = 10  # camera at 20 Hz on every 10th IMU sample
# Lossless PNG tuned for speed: zlib level 1 with run-length matching encodes a frame pair
# in ~2/3 of the time of OpenCV's default, at a similar size.
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]

DEFAULT_SPEC: dict[str, Any] = {
    "name": "sim",
    "rig": "tumvi",
    "scene": "room",
    "duration_s": 3.0,
    "trajectory": {"type": "handheld"},
    "imu": {"noise": True, "initial_bias": True, "bias_walk": True},
    "seeds": {"motion": 0, "imu": 0, "scene": 0},
}
_TOP_KEYS = set(DEFAULT_SPEC)


def load_spec(path: Path | str) -> dict[str, Any]:
    """Read a spec YAML file (a mapping)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "a simulator spec YAML file", "no such file")
    try:
        spec = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise DataError(path, None if line is None else line + 1, "valid YAML") from None
    if not isinstance(spec, dict):
        raise DataError(path, None, "a YAML mapping (name, rig, scene, duration_s, ...)")
    return spec


def normalize_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """Defaults filled in and every value checked (ConfigError names the bad key)."""
    if not isinstance(spec, dict):
        raise ConfigError("spec", type(spec).__name__, "a mapping")
    unknown = set(spec) - _TOP_KEYS
    if unknown:
        raise ConfigError("spec", sorted(unknown), f"keys among {sorted(_TOP_KEYS)}")
    out = copy.deepcopy(DEFAULT_SPEC)
    for key in ("name", "rig", "scene", "duration_s"):
        if key in spec:
            out[key] = spec[key]
    for key in ("imu", "seeds"):
        sub = spec.get(key) or {}
        if not isinstance(sub, dict) or set(sub) - set(out[key]):
            raise ConfigError(key, sub, f"a mapping with keys among {sorted(out[key])}")
        out[key].update(sub)
    traj = dict(spec.get("trajectory") or {"type": "handheld"})
    if out["rig"] not in RIGS:
        raise ConfigError("rig", out["rig"], f"one of {list(RIGS)}")
    if out["scene"] not in SCENES:
        raise ConfigError("scene", out["scene"], f"one of {list(SCENES)}")
    try:
        out["duration_s"] = float(out["duration_s"])
    except (TypeError, ValueError):
        raise ConfigError("duration_s", out["duration_s"], "a number of seconds") from None
    if not 0.5 <= out["duration_s"] <= 600:
        raise ConfigError("duration_s", out["duration_s"], "between 0.5 and 600 s")
    for key in ("noise", "initial_bias", "bias_walk"):
        if not isinstance(out["imu"][key], bool):
            raise ConfigError(f"imu.{key}", out["imu"][key], "true or false")
    for key, val in out["seeds"].items():
        if isinstance(val, bool) or not isinstance(val, int) or val < 0:
            raise ConfigError(f"seeds.{key}", val, "a non-negative integer")
    kind = traj.get("type", "handheld")
    if kind == "handheld":
        if "seed" in traj:
            out["seeds"]["motion"] = int(traj.pop("seed"))
        if set(traj) - {"type"}:
            raise ConfigError("trajectory", traj, "{type: handheld, seed: N}")
        out["trajectory"] = {"type": "handheld", "seed": out["seeds"]["motion"]}
    elif kind == "replay":
        if "gt_file" not in traj or set(traj) - {"type", "gt_file", "start_s"}:
            raise ConfigError("trajectory", traj, "{type: replay, gt_file: PATH, start_s: S}")
        out["trajectory"] = {
            "type": "replay",
            "gt_file": str(traj["gt_file"]),
            "start_s": float(traj.get("start_s", 0.0)),
        }
    else:
        raise ConfigError("trajectory.type", kind, "handheld or replay")
    out["name"] = str(out["name"])
    return out


def _trajectory(spec: dict[str, Any], rig: Rig, base_dir: Path | None) -> tuple[SE3Spline, int]:
    """The T_G_I spline and the time (ns) of its t = 0."""
    traj = spec["trajectory"]
    if traj["type"] == "handheld":
        return handheld(spec["seeds"]["motion"], spec["duration_s"], rig.T_I_C[:3, :3]), (
            HANDHELD_T0_NS
        )
    gt = Path(traj["gt_file"])
    if not gt.is_absolute() and base_dir is not None:
        gt = base_dir / gt
    spl = replay(gt, traj["start_s"], spec["duration_s"])
    t_first = int(read_groundtruth_csv(gt).t_ns[0])
    # Anchor on the real clock (rounded to the IMU period) so a twin lines up with its source.
    t0 = t_first + int(round(traj["start_s"] * 1e9 / IMU_DT_NS)) * IMU_DT_NS
    return spl, t0


def _fmt_rows(t_ns: np.ndarray, cols: np.ndarray) -> str:
    lines = [
        f"{int(t)}," + ",".join(f"{v:.12g}" for v in row) for t, row in zip(t_ns, cols, strict=True)
    ]
    return "\n".join(lines) + "\n"


def _matrix_yaml(T: np.ndarray) -> str:
    vals = [f"{v:.17g}" for v in T.reshape(-1)]
    rows = [", ".join(vals[4 * r : 4 * r + 4]) for r in range(4)]
    return "T_BS:\n  cols: 4\n  rows: 4\n  data: [" + ",\n         ".join(rows) + "]\n"


def _camera_yaml(rig: Rig, comment: str) -> str:
    cam = rig.camera
    model = {"pinhole-radtan": "radial-tangential", "equidistant": "equidistant"}.get(
        cam.model, "none"
    )
    intr = ", ".join(f"{v:.17g}" for v in cam.intrinsics)
    dist = ", ".join(f"{v:.17g}" for v in cam.distortion)
    return (
        "%YAML:1.0\n"
        "sensor_type: camera\n"
        f"comment: {comment}\n" + _matrix_yaml(rig.T_I_C) + f"rate_hz: {rig.camera_rate_hz:g}\n"
        f"resolution: [{cam.width}, {cam.height}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: [{intr}]\n"
        f"distortion_model: {model}\n"
        f"distortion_coefficients: [{dist}]\n"
    )


def _imu_yaml(rig: Rig) -> str:
    n = rig.imu_noise
    return (
        "%YAML:1.0\n"
        "sensor_type: imu\n"
        f"comment: synthetic IMU ({rig.name} densities)\n"
        + _matrix_yaml(np.eye(4))
        + f"rate_hz: {rig.imu_rate_hz:g}\n"
        f"gyroscope_noise_density: {n.gyro_noise:g}\n"
        f"gyroscope_random_walk: {n.gyro_walk:g}\n"
        f"accelerometer_noise_density: {n.accel_noise:g}\n"
        f"accelerometer_random_walk: {n.accel_walk:g}\n"
    )


def _write_frames(
    mav0: Path,
    t_cam: np.ndarray,
    render: Callable[[int], tuple[np.ndarray, np.ndarray]],
    workers: int,
    tick: Callable[[], None],
) -> None:
    """Render frame i with render(i) in this thread and encode the cam0 / depth0 PNGs on
    `workers` background threads (zlib releases the GIL, so encoding overlaps the next
    frame's ray casting; numpy's many small operations would not parallelize as well).
    workers = 0 encodes inline. The bytes do not depend on it."""
    for sub in ("cam0", "depth0"):
        (mav0 / sub / "data").mkdir(parents=True)
    names = [f"{int(t)}.png" for t in t_cam]

    def write(i: int, img: np.ndarray, mm: np.ndarray) -> None:
        cv2.imwrite(str(mav0 / "cam0" / "data" / names[i]), img, _PNG)
        cv2.imwrite(str(mav0 / "depth0" / "data" / names[i]), mm, _PNG)

    def frame(i: int) -> tuple[np.ndarray, np.ndarray]:
        img, depth = render(i)
        mm = np.rint(depth.astype(np.float64) * 1000.0)
        mm[(mm > 65535) | (mm < 0)] = 0
        return img, mm.astype(np.uint16)

    if workers <= 0:
        for i in range(len(names)):
            write(i, *frame(i))
            tick()
    else:
        pending: deque = deque()
        with ThreadPoolExecutor(workers) as pool:
            for i in range(len(names)):
                pending.append(pool.submit(write, i, *frame(i)))
                while len(pending) > 2 * workers:  # bounded memory
                    pending.popleft().result()
                tick()
            for fut in pending:
                fut.result()
    rows = [f"{int(t)},{name}" for t, name in zip(t_cam, names, strict=True)]
    table = "#timestamp [ns],filename\n" + "\n".join(rows) + "\n"
    for sub in ("cam0", "depth0"):
        (mav0 / sub / "data.csv").write_text(table)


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
    rig = get_rig(spec["rig"])
    spline, t0_ns = _trajectory(spec, rig, Path(base_dir) if base_dir is not None else None)
    n_imu = int(round(spec["duration_s"] * rig.imu_rate_hz)) + 1
    t_imu = t0_ns + np.arange(n_imu, dtype=np.int64) * IMU_DT_NS
    t_s = (t_imu - t0_ns) / 1e9
    sim = synthesize_imu(
        spline,
        t_imu,
        t0_ns,
        rig.imu_noise,
        spec["seeds"]["imu"],
        spec["imu"]["noise"],
        spec["imu"]["initial_bias"],
        spec["imu"]["bias_walk"],
    )
    R_G_I = spline.rotation(t_s)
    p_G_I = spline.position(t_s)
    v_G_I = spline.velocity(t_s)
    p_G_C = p_G_I + R_G_I.apply(rig.T_I_C[:3, 3])
    both = np.concatenate([p_G_I, p_G_C])
    scene = build_scene(spec["scene"], both.min(0), both.max(0), spec["seeds"]["scene"])
    renderer = Renderer(rig.camera, scene)
    cam_idx = np.arange(0, n_imu, CAM_EVERY)

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        mav0 = tmp / "mav0"

        bar = None
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=len(cam_idx), desc=f"render {spec['name']}", unit="frame")
        done = [0]

        def tick() -> None:
            done[0] += 1
            if bar is not None:
                bar.update(1)
            elif callable(progress):
                progress(done[0], len(cam_idx))

        def render(i: int) -> tuple[np.ndarray, np.ndarray]:
            k = cam_idx[i]
            return renderer.render(R_G_I[k].as_matrix() @ rig.T_I_C[:3, :3], p_G_C[k])

        try:
            _write_frames(mav0, t_imu[cam_idx], render, workers, tick)
        finally:
            if bar is not None:
                bar.close()
        imu_dir = mav0 / "imu0"
        imu_dir.mkdir()
        (imu_dir / "data.csv").write_text(
            "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
            "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
            + _fmt_rows(t_imu, np.concatenate([sim.imu.gyro, sim.imu.accel], axis=1))
        )
        (imu_dir / "sensor.yaml").write_text(_imu_yaml(rig))
        cam_yaml = _camera_yaml(rig, f"synthetic cam0 ({rig.source})")
        (mav0 / "cam0" / "sensor.yaml").write_text(cam_yaml)
        (mav0 / "depth0" / "sensor.yaml").write_text(
            cam_yaml.replace("sensor_type: camera", "sensor_type: depth")
        )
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
            "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n" + _fmt_rows(t_imu, gt)
        )
        (mav0 / "body.yaml").write_text("comment: synthetic body frame = imu0\n")
        (tmp / "spec.yaml").write_text(
            "# Synthetic sequence written by ffinit-sim from this spec.\n"
            + yaml.safe_dump(spec, sort_keys=True)
        )
        os.chmod(tmp, 0o755)
        _swap_into_place(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def _swap_into_place(tmp: Path, out_dir: Path) -> None:
    """Rename the finished folder onto out_dir; an earlier output is moved aside first."""
    old = None
    if out_dir.exists():
        old = out_dir.parent / f".{out_dir.name}.old.{os.getpid()}"
        os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
