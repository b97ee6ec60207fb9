"""ROS bags <-> ASL layout, with the ``rosbags`` package (pure Python, no ROS needed).

The official EuRoC and TUM-VI distributions are ROS1 bags. ``import_bag`` writes what the
ASL reader (``io.asl.read_sequence``) reads:

==============================================  ==========================================
bag topic (type)                                ASL file
==============================================  ==========================================
``/cam0/image_raw`` (sensor_msgs/Image,         ``mav0/cam0/data.csv`` + ``data/<t>.png``
mono8 | mono16 | bgr8 | rgb8, or Compressed)
``/imu0`` (sensor_msgs/Imu)                     ``mav0/imu0/data.csv`` (t, w xyz, a xyz)
``/vrpn_client/raw_transform`` (TUM-VI mocap,   ``mav0/mocap0/data.csv`` (t, p xyz, q wxyz)
geometry_msgs/TransformStamped)
``/vicon/firefly_sbx/firefly_sbx`` (EuRoC)      ``mav0/vicon0/data.csv`` (t, p xyz, q wxyz)
``/leica/position`` (EuRoC, PointStamped)       ``mav0/leica0/data.csv`` (t, p xyz)
==============================================  ==========================================

Timestamps are the message header stamps (sec * 1e9 + nsec, exact int64). Bags carry no
calibration: pass the dataset's Kalibr camchain or EuRoC ``sensor.yaml`` (``calib``), and for
EuRoC the 17-column ground truth of the ASL download (``groundtruth``): the Vicon marker is
not the IMU, the estimate file is. TUM-VI's mocap topic is already the IMU pose.
The output folder is built beside the target and renamed into place when complete.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ffinit_core.errors import ConfigError, DataError, FFInitError

CAM_TOPICS = ("/cam0/image_raw",)
IMU_TOPICS = ("/imu0",)
#: pose topics -> ASL folder
POSE_TOPICS = {
    "/vrpn_client/raw_transform": "mocap0",
    "/vicon/firefly_sbx/firefly_sbx": "vicon0",
}
POINT_TOPICS = {"/leica/position": "leica0"}

CAM_HEADER = "#timestamp [ns],filename"
IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
POSE_HEADER = (
    "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], "
    "q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"
)
POINT_HEADER = "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m]"


@dataclass
class ImportReport:
    """What an import wrote: counts per stream, topics used, and anything dropped."""

    out: Path
    images: int = 0
    imu: int = 0
    poses: dict[str, int] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)
    dropped_duplicates: int = 0
    calibration: str = ""

    def summary(self) -> str:
        gt = ", ".join(f"{k} {v}" for k, v in self.poses.items()) or "no ground truth"
        dup = (
            f", {self.dropped_duplicates} duplicate stamps dropped"
            if self.dropped_duplicates
            else ""
        )
        return (
            f"{self.out}: {self.images} images, {self.imu} IMU samples, {gt}"
            f"{dup}; calibration: {self.calibration or 'none (pass --calib)'}"
        )


def _stamp_ns(msg) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _fmt(v: float) -> str:
    # repr of a float64 is its shortest exact round trip: CSV values come back bit for bit.
    return repr(float(v))


def _image_array(msg, msgtype: str, bag: Path) -> np.ndarray:
    """The pixel array of a sensor_msgs/Image (or CompressedImage) as OpenCV writes it."""
    import cv2

    if msgtype.endswith("CompressedImage"):
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DataError(bag, None, "decodable compressed images", f"format {msg.format!r}")
        return img
    enc = msg.encoding.lower()
    dtypes = {
        "mono8": (np.uint8, 1),
        "8uc1": (np.uint8, 1),
        "mono16": (np.uint16, 1),
        "16uc1": (np.uint16, 1),
        "bgr8": (np.uint8, 3),
        "rgb8": (np.uint8, 3),
    }
    if enc not in dtypes:
        raise DataError(bag, None, f"images in one of {sorted(dtypes)}", f"encoding {enc!r}")
    dtype, ch = dtypes[enc]
    itemsize = np.dtype(dtype).itemsize
    raw = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
    raw = raw[:, : msg.width * ch * itemsize].copy()
    dt = np.dtype(dtype)
    img = raw.view(dt.newbyteorder(">") if msg.is_bigendian else dt).astype(dt)
    img = img.reshape(msg.height, msg.width, ch) if ch > 1 else img.reshape(msg.height, msg.width)
    return img[..., ::-1].copy() if enc == "rgb8" else img


def _pick(available: dict[str, str], wanted: Iterable[str], kinds: tuple[str, ...]) -> str | None:
    for t in wanted:
        if t in available:
            return t
    of_kind = [t for t, ty in available.items() if ty.split("/")[-1] in kinds]
    return of_kind[0] if len(of_kind) == 1 else None


def import_bag(
    bag: Path | str,
    out: Path | str,
    cam_topic: str | None = None,
    imu_topic: str | None = None,
    calib: Path | str | None = None,
    imu_yaml: Path | str | None = None,
    groundtruth: Path | str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ImportReport:
    """Write the ASL layout of ``bag`` (ROS1 .bag file or ROS2 folder) into ``out``.

    cam_topic / imu_topic default to /cam0/image_raw and /imu0 (or the only topic of that
    type). calib: a Kalibr camchain (copied to camchain-imucam.yaml beside mav0) or an EuRoC
    cam0 sensor.yaml; imu_yaml: an EuRoC imu0 sensor.yaml (noise densities); groundtruth: a
    17-column EuRoC CSV copied to state_groundtruth_estimate0. progress(done, total).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag, out = Path(bag), Path(out)
    if not bag.exists():
        raise DataError(bag, None, "a ROS bag file (.bag) or a ROS2 bag folder")
    if out.exists() and any(out.iterdir()):
        raise ConfigError("out", str(out), "a new or empty folder (it is never overwritten)")
    calib_kind = _calib_kind(calib) if calib is not None else ""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        report = ImportReport(out=out, calibration=calib_kind)
        mav0 = tmp / "mav0"
        (mav0 / "cam0" / "data").mkdir(parents=True)
        (mav0 / "imu0").mkdir(parents=True)
        try:
            reader_cm = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader = reader_cm.__enter__()
        except Exception as exc:  # noqa: BLE001 - any unreadable bag: one clear line
            raise DataError(
                bag, None, "a readable ROS bag", f"{type(exc).__name__}: {exc}"
            ) from exc
        try:
            _read_into(reader, bag, mav0, cam_topic, imu_topic, report, progress)
        except FFInitError:
            raise
        except Exception as exc:  # noqa: BLE001 - a bag damaged after its index: one line
            raise DataError(
                bag, None, "a readable ROS bag (every message)", f"{type(exc).__name__}: {exc}"
            ) from exc
        finally:
            reader_cm.__exit__(None, None, None)
        _copy_extras(tmp, mav0, calib, calib_kind, imu_yaml, groundtruth)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
        return report
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def _read_into(reader, bag, mav0, cam_topic, imu_topic, report, progress) -> None:
    import cv2

    available = {c.topic: c.msgtype for c in reader.connections}
    cam = cam_topic or _pick(available, CAM_TOPICS, ("Image", "CompressedImage"))
    imu = imu_topic or _pick(available, IMU_TOPICS, ("Imu",))
    for name, topic in (("camera", cam), ("IMU", imu)):
        if topic is None or topic not in available:
            raise DataError(
                bag, None, f"a {name} topic (found: {', '.join(sorted(available)) or 'none'})"
            )
    gt_topics = {t: f for t, f in {**POSE_TOPICS, **POINT_TOPICS}.items() if t in available}
    report.topics = {"cam0": cam, "imu0": imu, **{f: t for t, f in gt_topics.items()}}
    wanted = [c for c in reader.connections if c.topic in (cam, imu, *gt_topics)]
    total = sum(c.msgcount for c in wanted)
    cam_rows: dict[int, str] = {}
    imu_rows: dict[int, list[float]] = {}
    gt_rows: dict[str, dict[int, list[float]]] = {f: {} for f in gt_topics.values()}
    for done, (conn, _, data) in enumerate(reader.messages(connections=wanted), 1):
        msg = reader.deserialize(data, conn.msgtype)
        t = _stamp_ns(msg)
        if conn.topic == cam:
            if t in cam_rows:
                report.dropped_duplicates += 1
            else:
                name = f"{t}.png"
                if not cv2.imwrite(
                    str(mav0 / "cam0" / "data" / name), _image_array(msg, conn.msgtype, bag)
                ):
                    raise DataError(mav0 / "cam0" / "data" / name, None, "a writable image file")
                cam_rows[t] = name
        elif conn.topic == imu:
            w, a = msg.angular_velocity, msg.linear_acceleration
            report.dropped_duplicates += t in imu_rows
            imu_rows.setdefault(t, [w.x, w.y, w.z, a.x, a.y, a.z])
        elif conn.topic in POSE_TOPICS:
            tr = msg.transform
            row = [
                tr.translation.x,
                tr.translation.y,
                tr.translation.z,
                tr.rotation.w,
                tr.rotation.x,
                tr.rotation.y,
                tr.rotation.z,
            ]
            gt_rows[POSE_TOPICS[conn.topic]].setdefault(t, row)
        else:
            p = msg.point
            gt_rows[POINT_TOPICS[conn.topic]].setdefault(t, [p.x, p.y, p.z])
        if progress is not None:
            progress(done, total)
    _write_csv(mav0 / "cam0" / "data.csv", CAM_HEADER, {t: [n] for t, n in cam_rows.items()})
    _write_csv(mav0 / "imu0" / "data.csv", IMU_HEADER, imu_rows)
    for folder, rows in gt_rows.items():
        if rows:
            header = POINT_HEADER if folder in POINT_TOPICS.values() else POSE_HEADER
            _write_csv(mav0 / folder / "data.csv", header, rows)
            report.poses[folder] = len(rows)
    report.images, report.imu = len(cam_rows), len(imu_rows)
    if not cam_rows or not imu_rows:
        raise DataError(bag, None, f"messages on {cam} and {imu}", "an empty stream")


def _write_csv(path: Path, header: str, rows: dict[int, list]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [header]
    for t in sorted(rows):
        lines.append(",".join([str(t)] + [v if isinstance(v, str) else _fmt(v) for v in rows[t]]))
    path.write_text("\n".join(lines) + "\n")


def _calib_kind(calib: Path | str) -> str:
    """``camchain`` (Kalibr, has T_cam_imu) or ``sensor.yaml`` (EuRoC, has T_BS)."""
    path = Path(calib)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DataError(path, None, "a readable calibration YAML") from exc
    if "T_cam_imu" in text:
        return "camchain"
    if "T_BS" in text:
        return "sensor.yaml"
    raise DataError(path, None, "a Kalibr camchain (T_cam_imu) or an EuRoC sensor.yaml (T_BS)")


def _copy_extras(root, mav0, calib, calib_kind, imu_yaml, groundtruth) -> None:
    if calib is not None:
        dest = (
            root / "camchain-imucam.yaml"
            if calib_kind == "camchain"
            else mav0 / "cam0" / "sensor.yaml"
        )
        shutil.copyfile(calib, dest)
    if imu_yaml is not None:
        shutil.copyfile(imu_yaml, mav0 / "imu0" / "sensor.yaml")
    if groundtruth is not None:
        gt = Path(groundtruth)
        if not gt.is_file():
            raise DataError(gt, None, "a 17-column EuRoC ground-truth CSV")
        (mav0 / "state_groundtruth_estimate0").mkdir(exist_ok=True)
        shutil.copyfile(gt, mav0 / "state_groundtruth_estimate0" / "data.csv")


# ---------------------------------------------------------------------------------------------
# the inverse: ASL -> ROS1 bag (to share synthetic sequences with ROS tools, and for tests)
# ---------------------------------------------------------------------------------------------
def export_bag(
    asl: Path | str,
    bag: Path | str,
    pose_topic: str = "/vrpn_client/raw_transform",
    max_frames: int | None = None,
) -> Path:
    """Write cam0 (mono8/mono16 Image), imu0 (Imu) and the ground-truth pose
    (TransformStamped on ``pose_topic``) of an ASL folder into a ROS1 bag."""
    import cv2
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from ffinit_core.io.asl import find_mav0
    from ffinit_core.io.csvtable import read_csv_table

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    mav0 = find_mav0(asl)
    bag = Path(bag)
    if bag.exists():
        bag.unlink()

    def header(t: int, frame: str):
        return T["std_msgs/msg/Header"](
            seq=0,
            stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
            frame_id=frame,
        )

    cams = (mav0 / "cam0" / "data.csv").read_text().splitlines()[1:]
    cams = [line.split(",") for line in cams if line.strip()][:max_frames]
    t_end = int(cams[-1][0]) if max_frames else None
    with Writer(bag) as w:
        c_cam = w.add_connection("/cam0/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        c_imu = w.add_connection("/imu0", "sensor_msgs/msg/Imu", typestore=ts)
        for t_str, name in cams:
            t = int(t_str)
            img = cv2.imread(str(mav0 / "cam0" / "data" / name.strip()), cv2.IMREAD_UNCHANGED)
            enc = "mono16" if img.dtype == np.uint16 else "mono8"
            msg = T["sensor_msgs/msg/Image"](
                header=header(t, "cam0"),
                height=img.shape[0],
                width=img.shape[1],
                encoding=enc,
                is_bigendian=0,
                step=img.shape[1] * img.itemsize,
                data=np.frombuffer(img.tobytes(), np.uint8),
            )
            w.write(c_cam, t, ts.serialize_ros1(msg, "sensor_msgs/msg/Image"))
        imu = read_csv_table(mav0 / "imu0" / "data.csv", 7, "IMU")
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        zeros = np.zeros(9)
        for row, t in zip(imu.values, imu.t_ns, strict=True):
            if t_end is not None and t > t_end:
                break
            msg = T["sensor_msgs/msg/Imu"](
                header=header(int(t), "imu0"),
                orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=zeros,
                angular_velocity=V3(x=row[0], y=row[1], z=row[2]),
                angular_velocity_covariance=zeros,
                linear_acceleration=V3(x=row[3], y=row[4], z=row[5]),
                linear_acceleration_covariance=zeros,
            )
            w.write(c_imu, int(t), ts.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
        gt_file = next(
            (
                mav0 / s / "data.csv"
                for s in ("mocap0", "state_groundtruth_estimate0")
                if (mav0 / s / "data.csv").is_file()
            ),
            None,
        )
        if gt_file is not None:
            c_gt = w.add_connection(pose_topic, "geometry_msgs/msg/TransformStamped", typestore=ts)
            gt = read_csv_table(gt_file, (8, 17), "ground truth")
            for row, t in zip(gt.values, gt.t_ns, strict=True):
                if t_end is not None and t > t_end:
                    break
                msg = T["geometry_msgs/msg/TransformStamped"](
                    header=header(int(t), "world"),
                    child_frame_id="imu",
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=V3(x=row[0], y=row[1], z=row[2]),
                        rotation=Q(w=row[3], x=row[4], y=row[5], z=row[6]),
                    ),
                )
                w.write(c_gt, int(t), ts.serialize_ros1(msg, "geometry_msgs/msg/TransformStamped"))
    return bag
