"""Fuzzed bad input: every reader ends in a one-line error naming the file, or the true values.

For each reader hypothesis generates a valid file from random values (the truth), then one
mutation from a known class: truncated, corrupted (a flipped byte, binary garbage),
reordered (unsorted or duplicated stamps), wrong-typed (NaN / inf, words, lists, bools in
number fields), missing pieces (frames, keys, columns, an empty file), wrong image sizes, a
calibration that does not match the images. The oracle is independent of the reader:

- a mutation that makes the file invalid must raise DataError / ConfigError whose message
  names the file (and the line or field where the mutation put it) on one line;
- an input left valid (no mutation, a cut exactly at a row end) must read back the values it
  was generated from (exactly, or to the printed precision);
- anything else (a traceback-type exception: OverflowError, UnicodeDecodeError, KeyError,
  RecursionError, ...) fails the test: an escape.

CI runs ``FFINIT_FUZZ_EXAMPLES`` (default 25) examples per reader; ``benchmarks/fuzz_readers.py``
runs many more and prints the count per reader. Escapes found and fixed are in
docs/reliability.md.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ffinit_core.errors import ConfigError, DataError, FFInitError
from ffinit_core.io.imu_limits import ACCEL_LIMIT, GYRO_LIMIT

FUZZ_EXAMPLES = int(os.environ.get("FFINIT_FUZZ_EXAMPLES", "25"))
FUZZ = settings(
    max_examples=FUZZ_EXAMPLES,
    deadline=None,
    derandomize=os.environ.get("FFINIT_FUZZ_RANDOM", "") == "",  # CI: the same cases each run
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
    report_multiple_bugs=False,
    # no shrinking unless asked: a failing case is printed as found (shrinking large drawn
    # matrices took minutes)
    phases=tuple(Phase)
    if os.environ.get("FFINIT_FUZZ_SHRINK")
    else (Phase.explicit, Phase.generate),
)
#: Examples tried per reader in this process (benchmarks/fuzz_readers.py prints it).
CASES: Counter[str] = Counter()

finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
bad_number = st.sampled_from(
    ["nan", "inf", "-inf", "NaN", "abc", "1,2", "0x1G", "--1", "", "1e999"]
)
bad_value = st.one_of(
    st.sampled_from(
        [".nan", ".inf", "-.inf", "abc", "[]", "[1, 2]", "{a: 1}", "true", "null", "-5"]
    ),
    st.text(alphabet="xyz!@", min_size=1, max_size=5),
)
garbage = st.binary(min_size=1, max_size=400).map(lambda b: b"\xff\xfe" + b)  # never UTF-8


@contextmanager
def scratch() -> Iterator[Path]:
    d = tempfile.mkdtemp(prefix="ffinit-fuzz-")
    try:
        yield Path(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)


def expect_error(call: Callable[[], object], path: Path, line: int | None = None) -> FFInitError:
    """call() must raise DataError / ConfigError naming ``path`` (and ``line``) in one line."""
    try:
        got = call()
    except (DataError, ConfigError) as exc:
        msg = str(exc)
        assert "\n" not in msg, msg
        assert str(path) in msg or path.name in msg, msg
        if line is not None:
            assert isinstance(exc, DataError) and exc.line == line, msg
        return exc
    raise AssertionError(f"{path}: invalid input read without an error: {got!r}"[:400])


def reject_or_truth(call: Callable[[], object], path: Path, check: Callable[[object], None]):
    """An input that may or may not stay valid: an error naming the file, or the truth."""
    try:
        got = call()
    except (DataError, ConfigError) as exc:
        assert "\n" not in str(exc) and (str(path) in str(exc) or path.name in str(exc))
        return
    check(got)


def fmt(v: float) -> str:
    return repr(float(v))


# ----------------------------------------------------------------------------- CSV (IMU)
@st.composite
def imu_rows(draw, min_rows: int = 2) -> tuple[list[int], list[list[float]]]:
    n = draw(st.integers(min_rows, 12))
    steps = draw(st.lists(st.integers(1, 10**7), min_size=n, max_size=n))
    t0 = draw(st.integers(0, 2 * 10**18))
    t = list(np.cumsum([t0, *steps[1:]]).tolist())
    # values a real IMU can report (ffinit_core/io/imu_limits.py: beyond, the reader refuses)
    gyro = st.floats(-GYRO_LIMIT, GYRO_LIMIT, allow_nan=False)
    accel = st.floats(-ACCEL_LIMIT, ACCEL_LIMIT, allow_nan=False)
    sample = st.tuples(gyro, gyro, gyro, accel, accel, accel).map(list)
    vals = draw(st.lists(sample, min_size=n, max_size=n))
    return t, vals


def imu_text(t: list[int], vals: list[list[float]]) -> str:
    rows = ["#timestamp [ns],wx,wy,wz,ax,ay,az"]
    rows += [f"{ti}," + ",".join(fmt(v) for v in row) for ti, row in zip(t, vals, strict=True)]
    return "\n".join(rows) + "\n"


IMU_MUTATIONS = (
    "none", "swap", "duplicate", "nonfinite", "word", "drop_cell", "extra_cell", "cut_mid_row",
    "cut_at_row_end", "empty", "garbage", "huge_stamp", "float_stamp", "impossible",
)  # fmt: skip


@FUZZ
@given(rows=imu_rows(), mutation=st.sampled_from(IMU_MUTATIONS), data=st.data())
def test_fuzz_imu_csv(rows, mutation, data):
    """imu0/data.csv through the sequence's IMU reader."""
    from ffinit_core.io.asl import read_imu

    CASES["ASL imu0/data.csv"] += 1
    t, vals = rows
    n = len(t)
    text = imu_text(t, vals)
    lines = text.splitlines()
    i = data.draw(st.integers(1, n))  # the data row mutated (file line i + 1)
    line = i + 1
    with scratch() as d:
        path = d / "data.csv"
        if mutation == "none":
            path.write_text(text)
            imu = read_imu(path)
            assert imu.t_ns.tolist() == t
            assert np.array_equal(np.hstack([imu.gyro, imu.accel]), np.asarray(vals))
            return
        if mutation == "cut_at_row_end":
            path.write_text("\n".join(lines[: i + 1]) + "\n")
            imu = read_imu(path)
            assert imu.t_ns.tolist() == t[:i] and np.array_equal(
                imu.accel[:, 0], [v[3] for v in vals[:i]]
            )
            return
        cells = lines[line - 1].split(",")
        if mutation in ("swap", "duplicate"):
            if n < 2:
                return
            i = max(i, 2)
            line = i + 1
            prev = lines[line - 2].split(",")[0]
            cells = lines[line - 1].split(",")
            cells[0] = prev if mutation == "duplicate" else str(int(prev) - 1)
        elif mutation == "nonfinite":
            cells[data.draw(st.integers(1, 6))] = data.draw(st.sampled_from(["nan", "inf", "-inf"]))
        elif mutation == "word":
            cells[data.draw(st.integers(1, 6))] = data.draw(
                bad_number.filter(lambda s: s not in ("nan", "inf", "-inf", "NaN", "1e999"))
            )
        elif mutation == "drop_cell":
            del cells[data.draw(st.integers(1, 6))]
        elif mutation == "extra_cell":
            cells.append(fmt(data.draw(finite)))
        elif mutation == "cut_mid_row":  # an interrupted copy: the last row ends in a cell
            lines = lines[:line]
            cells = cells[: data.draw(st.integers(1, 6))]
        elif mutation == "impossible":  # a reading beyond any IMU's full scale
            col = data.draw(st.integers(1, 6))
            limit = GYRO_LIMIT if col <= 3 else ACCEL_LIMIT
            cells[col] = fmt(
                data.draw(st.sampled_from([-1, 1])) * limit * data.draw(st.floats(1.001, 1e6))
            )
        elif mutation == "huge_stamp":
            cells[0] = str(data.draw(st.sampled_from([2**63, 10**20, -(2**63) - 1])))
        elif mutation == "float_stamp":
            cells[0] = data.draw(st.sampled_from(["1.5e18", "12.0", "0x10"]))
        if mutation == "empty":
            path.write_text(data.draw(st.sampled_from(["", "\n", "#only a comment\n"])))
            expect_error(lambda: read_imu(path), path)
            return
        if mutation == "garbage":
            path.write_bytes(data.draw(garbage))
            expect_error(lambda: read_imu(path), path)
            return
        if mutation == "cut_mid_row" and len(cells) == 1 and line == 2:
            line = None  # a lone number on the first row is taken as a header: "no data rows"
        if mutation == "nonfinite" and cells[1:] and "1e999" in cells:
            pass
        lines[(line or 2) - 1] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
        expect_error(lambda: read_imu(path), path, line)


# ----------------------------------------------------------------------------- cam0 / depth0
@st.composite
def small_sequence(draw):
    n = draw(st.integers(2, 5))
    w = draw(st.integers(8, 40))
    h = draw(st.integers(8, 40))
    depth = draw(st.booleans())
    return n, w, h, depth


def write_tiny_asl(root: Path, n: int, w: int, h: int, depth: bool) -> Path:
    """A tiny ASL sequence (pinhole w x h) with n frames, the IMU and 17-column gt."""
    mav0 = root / "mav0"
    t_cam = [10**12 + k * 50_000_000 for k in range(n)]
    for sub in ("cam0", "depth0") if depth else ("cam0",):
        (mav0 / sub / "data").mkdir(parents=True)
        rows = ["#timestamp [ns],filename"]
        for k, t in enumerate(t_cam):
            if sub == "cam0":
                img = np.full((h, w), 10 + 20 * k, np.uint8)
            else:
                img = np.full((h, w), 1000 + k, np.uint16)
            cv2.imwrite(str(mav0 / sub / "data" / f"{t}.png"), img)
            rows.append(f"{t},{t}.png")
        (mav0 / sub / "data.csv").write_text("\n".join(rows) + "\n")
    (mav0 / "cam0" / "sensor.yaml").write_text(
        "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n"
        "  data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"
        f"rate_hz: 20\nresolution: [{w}, {h}]\ncamera_model: pinhole\n"
        f"intrinsics: [{w}, {w}, {w / 2}, {h / 2}]\ndistortion_model: none\n"
    )
    (mav0 / "imu0").mkdir(parents=True)
    t_imu = range(t_cam[0], t_cam[-1] + 1, 5_000_000)
    (mav0 / "imu0" / "data.csv").write_text("\n".join(f"{t},0,0,0,0,0,9.81" for t in t_imu) + "\n")
    return root


SEQ_MUTATIONS = (
    "none", "missing_frame", "missing_csv", "empty_name", "swap", "duplicate", "three_cols",
    "wrong_size", "calib_size", "depth_size", "depth_stamps", "depth_8bit", "image_garbage",
    "image_truncated", "image_flipped", "image_empty", "depth_truncated", "color_frame",
)  # fmt: skip


@FUZZ
@given(shape=small_sequence(), mutation=st.sampled_from(SEQ_MUTATIONS), data=st.data())
def test_fuzz_frames_and_depth(shape, mutation, data):
    """cam0/ and depth0/ (data.csv + PNG files) through read_sequence and the frame loaders:
    every frame that reads back is the image that was written."""
    from ffinit_core.io.asl import read_sequence

    CASES["ASL cam0/depth0 data.csv + PNG"] += 1
    n, w, h, depth = shape
    if mutation.startswith("depth") and not depth:
        mutation = "none"
    k = data.draw(st.integers(0, n - 1))
    with scratch() as d:
        root = write_tiny_asl(d / "seq", n, w, h, depth)
        cam = root / "mav0" / "cam0"
        csv = cam / "data.csv"
        lines = csv.read_text().splitlines()
        t_k = lines[k + 1].split(",")[0]
        png = cam / "data" / f"{t_k}.png"
        dpng = root / "mav0" / "depth0" / "data" / f"{t_k}.png"

        def load_all():
            seq = read_sequence(root)
            imgs = seq.frames.load_images(range(len(seq.frames)))
            deps = [seq.frames.load_depth(j) for j in range(len(seq.frames))] if depth else []
            return imgs, deps

        def truth(got) -> None:
            imgs, deps = got
            assert len(imgs) == n
            for j, img in enumerate(imgs):
                assert img.shape == (h, w) and np.all(img == 10 + 20 * j)
            for j, dep in enumerate(deps):
                assert dep.shape == (h, w) and np.allclose(dep, (1000 + j) / 1000.0)

        if mutation == "none":
            truth(load_all())
            return
        if mutation == "missing_frame":
            png.unlink()
            expect_error(load_all, csv, k + 2)
        elif mutation == "missing_csv":
            csv.unlink()
            expect_error(load_all, csv)
        elif mutation == "empty_name":
            lines[k + 1] = f"{t_k},"
            csv.write_text("\n".join(lines) + "\n")
            expect_error(load_all, csv, k + 2)
        elif mutation in ("swap", "duplicate"):
            if n < 2:
                return
            j = max(k, 1)
            prev = int(lines[j].split(",")[0])
            t_new = prev if mutation == "duplicate" else prev - 1
            lines[j + 1] = f"{t_new},{lines[j + 1].split(',')[1]}"
            csv.write_text("\n".join(lines) + "\n")
            expect_error(load_all, csv, j + 2)
        elif mutation == "three_cols":
            lines[k + 1] += ",extra"
            csv.write_text("\n".join(lines) + "\n")
            expect_error(load_all, csv, k + 2)
        elif mutation == "wrong_size":
            cv2.imwrite(str(png), np.zeros((h + 1, w), np.uint8))
            expect_error(load_all, png)
        elif mutation == "calib_size":  # the calibration of another camera
            yml = cam / "sensor.yaml"
            yml.write_text(yml.read_text().replace(f"[{w}, {h}]", f"[{w * 2}, {h}]"))
            expect_error(load_all, cam / "data" / f"{lines[1].split(',')[0]}.png")
        elif mutation == "depth_size":
            cv2.imwrite(str(dpng), np.zeros((h, w + 3), np.uint16))
            expect_error(load_all, dpng)
        elif mutation == "depth_stamps":
            dcsv = root / "mav0" / "depth0" / "data.csv"
            dl = dcsv.read_text().splitlines()
            del dl[k + 1]
            dcsv.write_text("\n".join(dl) + "\n")
            expect_error(load_all, dcsv)
        elif mutation == "depth_8bit":
            cv2.imwrite(str(dpng), np.zeros((h, w), np.uint8))
            expect_error(load_all, dpng)
        elif mutation == "color_frame":  # a colour PNG of the same scene reads as its grey
            cv2.imwrite(str(png), np.full((h, w, 3), 10 + 20 * k, np.uint8))
            truth(load_all())
        else:
            target = dpng if mutation == "depth_truncated" else png
            raw = target.read_bytes()
            if mutation in ("image_truncated", "depth_truncated"):
                raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
            elif mutation == "image_flipped":
                b = bytearray(raw)
                pos = data.draw(st.integers(0, len(b) - 1))
                b[pos] ^= data.draw(st.integers(1, 255))
                raw = bytes(b)
            elif mutation == "image_garbage":
                raw = data.draw(st.binary(min_size=0, max_size=300))
            else:
                raw = b""
            target.write_bytes(raw)
            reject_or_truth(load_all, target, truth)  # a flip in an unused byte may be harmless


# ----------------------------------------------------------------------------- calibration YAML
@st.composite
def calib_values(draw):
    w = draw(st.integers(16, 2048))
    h = draw(st.integers(16, 2048))
    fx, fy = draw(st.floats(50, 2000)), draw(st.floats(50, 2000))
    cx, cy = draw(st.floats(0, w)), draw(st.floats(0, h))
    dist = draw(st.sampled_from(["radtan", "equidistant", "none"]))
    d = draw(st.lists(st.floats(-0.5, 0.5), min_size=4, max_size=4)) if dist != "none" else []
    q = draw(
        st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)
    )
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3))
    return {"w": w, "h": h, "K": [fx, fy, cx, cy], "dist": dist, "D": d, "T": T}


def _flow(vals) -> str:
    return "[" + ", ".join(fmt(v) for v in np.ravel(vals)) + "]"


def euroc_sensor_text(c) -> str:
    model = {"radtan": "radial-tangential", "equidistant": "equidistant", "none": "none"}
    return (
        "%YAML:1.0\nsensor_type: camera\ncomment: fuzzed\n"
        f"T_BS:\n  cols: 4\n  rows: 4\n  data: {_flow(c['T'])}\n"
        f"rate_hz: 20\nresolution: [{c['w']}, {c['h']}]\ncamera_model: pinhole\n"
        f"intrinsics: {_flow(c['K'])}\ndistortion_model: {model[c['dist']]}\n"
        f"distortion_coefficients: {_flow(c['D'])}\n"
    )


def kalibr_text(c) -> str:
    rows = "\n".join(f"  - {_flow(r)}" for r in c["T"])
    return (
        "cam0:\n  T_cam_imu:\n" + rows.replace("  - ", "  - ") + "\n"
        "  camera_model: pinhole\n"
        f"  distortion_coeffs: {_flow(c['D'])}\n  distortion_model: {c['dist']}\n"
        f"  intrinsics: {_flow(c['K'])}\n  resolution: [{c['w']}, {c['h']}]\n"
        "  rate_hz: 20\n"
    )


def opencv_text(c) -> str:
    fx, fy, cx, cy = c["K"]
    K = [fx, 0, cx, 0, fy, cy, 0, 0, 1]
    nd = len(c["D"])
    return (
        "%YAML:1.0\n---\n"
        f"image_width: {c['w']}\nimage_height: {c['h']}\n"
        f"camera_model: pinhole\ndistortion_model: {c['dist']}\n"
        f"camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {_flow(K)}\n"
        f"distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {nd}\n   dt: d\n"
        f"   data: {_flow(c['D']) if nd else '[]'}\n"
        f"T_imu_cam: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: {_flow(c['T'])}\n"
    )


#: keys whose value a mutation replaces or deletes
CALIB_KEYS = ("resolution", "intrinsics", "distortion_model", "camera_model", "rate_hz",
              "data", "distortion_coeffs", "distortion_coefficients", "image_width", "rows",
              "cols")  # fmt: skip
CALIB_MUTATIONS = ("none", "value", "delete_key", "truncate", "garbage", "flip", "bad_rotation",
                   "indent")  # fmt: skip


def _calib_truth(c, T_expected: np.ndarray):
    def check(calib) -> None:
        cam = calib.camera
        assert (cam.width, cam.height) == (c["w"], c["h"])
        assert np.allclose(cam.intrinsics, c["K"])
        assert np.allclose(cam.distortion, c["D"])
        assert np.allclose(calib.T_I_C, T_expected, atol=1e-9)
        assert calib.camera_rate_hz == 20.0

    return check


@FUZZ
@given(
    c=calib_values(),
    flavour=st.sampled_from(["euroc", "kalibr", "opencv"]),
    mutation=st.sampled_from(CALIB_MUTATIONS),
    data=st.data(),
)
def test_fuzz_calibration_yaml(c, flavour, mutation, data):
    """EuRoC sensor.yaml, Kalibr camchain, OpenCV FileStorage through read_calibration."""
    from ffinit_core.io.calib import invert_T, read_calibration

    CASES[f"calibration YAML ({flavour})"] += 1
    text = {"euroc": euroc_sensor_text, "kalibr": kalibr_text, "opencv": opencv_text}[flavour](c)
    T_expected = invert_T(c["T"]) if flavour == "kalibr" else c["T"]
    with scratch() as d:
        path = d / ("camchain-imucam.yaml" if flavour == "kalibr" else "sensor.yaml")

        def read():
            return read_calibration(path)

        if mutation == "none":
            path.write_text(text)
            _calib_truth(c, T_expected)(read())
            return
        lines = text.splitlines()
        keyed = [i for i, ln in enumerate(lines) if re.match(r"\s*(\w+):\s*\S", ln)
                 and ln.split(":")[0].strip() in CALIB_KEYS]  # fmt: skip
        if mutation in ("value", "delete_key") and keyed:
            i = data.draw(st.sampled_from(keyed))
            key = lines[i].split(":")[0].strip()
            indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
            if mutation == "value":
                value = data.draw(bad_value)
                if key == "distortion_model" and value in ("null",):
                    value = "abc"  # null means "none" there (a valid pinhole camera)
                lines[i] = f"{indent}{key}: {value}"
            else:
                del lines[i]
            path.write_text("\n".join(lines) + "\n")
            # defaults: 20 Hz, no coefficients, 4x4 EuRoC T_BS without rows / cols, pinhole
            optional = {"rate_hz", "distortion_coeffs", "distortion_coefficients", "rows", "cols",
                        "camera_model"}  # fmt: skip
            if mutation == "delete_key" and key in optional:
                # the default is then the value: true for rows / cols, else a rejection
                reject_or_truth(read, path, _calib_truth(c, T_expected))
            elif mutation == "delete_key" and key == "distortion_model" and not c["D"]:
                reject_or_truth(read, path, _calib_truth(c, T_expected))
            elif mutation == "value" and key in ("distortion_coeffs", "distortion_coefficients"):
                if value == "[]" and not c["D"]:
                    reject_or_truth(read, path, _calib_truth(c, T_expected))
                else:
                    expect_error(read, path)
            else:
                expect_error(read, path)
        elif mutation == "truncate":
            # A cut inside the file's last token shortens its last value into another valid
            # one (Kalibr's "rate_hz: 20" -> "rate_hz: 2"): no reader can tell that file from
            # a real one (no checksum), so the cuts end before the last token.
            last_token = text.rstrip().rfind(" ") + 1
            cut = data.draw(st.integers(0, last_token - 1))
            path.write_text(text[:cut])
            reject_or_truth(read, path, _calib_truth(c, T_expected))
        elif mutation == "garbage":
            path.write_bytes(data.draw(garbage))
            expect_error(read, path)
        elif mutation == "flip":
            b = bytearray(text.encode())
            pos = data.draw(st.integers(0, len(b) - 1))
            b[pos] = data.draw(st.sampled_from(list(b"[]{}:,-\t\"'!&*\x00\xff")))
            path.write_bytes(bytes(b))
            reject_or_truth(read, path, _calib_truth(c, T_expected))
        elif mutation == "bad_rotation":  # a scaled rotation block: not rigid
            T = c["T"].copy()
            T[:3, :3] *= data.draw(st.floats(1.01, 3.0))
            bad = dict(c, T=T)
            fn = {"euroc": euroc_sensor_text, "kalibr": kalibr_text, "opencv": opencv_text}[flavour]
            path.write_text(fn(bad))
            expect_error(read, path)
        else:  # "indent": the file's structure shifted (a key moved out of its mapping)
            i = data.draw(st.integers(0, len(lines) - 1))
            lines[i] = "   " + lines[i]
            path.write_text("\n".join(lines) + "\n")
            reject_or_truth(read, path, _calib_truth(c, T_expected))


@FUZZ
@given(
    noise=st.lists(st.floats(1e-6, 1.0), min_size=4, max_size=4),
    rate=st.floats(50, 1000),
    mutation=st.sampled_from(["none", "value", "delete", "garbage"]),
    data=st.data(),
)
def test_fuzz_imu_sensor_yaml(noise, rate, mutation, data):
    """imu0/sensor.yaml noise densities (parse_noise via the EuRoC reader)."""
    from ffinit_core.io.calib import load_yaml, parse_noise

    CASES["ASL imu0/sensor.yaml"] += 1
    keys = ["gyroscope_noise_density", "gyroscope_random_walk",
            "accelerometer_noise_density", "accelerometer_random_walk"]  # fmt: skip
    lines = ["%YAML:1.0", "sensor_type: imu", f"rate_hz: {fmt(rate)}"]
    lines += [f"{k}: {fmt(v)}" for k, v in zip(keys, noise, strict=True)]
    with scratch() as d:
        path = d / "sensor.yaml"

        def read():
            return parse_noise(*load_yaml(path, "IMU sensor.yaml"), path)

        if mutation == "none":
            path.write_text("\n".join(lines) + "\n")
            got = read()
            assert np.allclose(
                [got.gyro_noise, got.gyro_walk, got.accel_noise, got.accel_walk], noise
            )
            assert got.rate_hz == pytest.approx(rate)
            return
        i = data.draw(st.integers(2, len(lines) - 1))
        key = lines[i].split(":")[0]
        if mutation == "value":
            lines[i] = f"{key}: {data.draw(bad_value)}"
            path.write_text("\n".join(lines) + "\n")
            expect_error(read, path, i + 1)
        elif mutation == "delete":
            del lines[i]
            path.write_text("\n".join(lines) + "\n")
            got = read()  # no noise (the caller's default) or the 200 Hz default rate
            if key == "rate_hz":
                assert got.rate_hz == 200.0
            else:
                assert got is None
        else:
            path.write_bytes(data.draw(garbage))
            expect_error(read, path)


# ----------------------------------------------------------------------------- ground truth
@st.composite
def gt_rows(draw):
    n = draw(st.integers(1, 8))
    t0 = draw(st.integers(0, 10**18))
    t = [t0 + k * draw(st.integers(1, 10**7)) for k in range(n)]
    t = sorted(set(t))
    cols = draw(st.sampled_from([8, 17]))
    rows = []
    for _ in t:
        p = draw(st.lists(finite, min_size=3, max_size=3))
        q = draw(
            st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
                lambda v: np.linalg.norm(v) > 0.2
            )
        )
        q = list(np.asarray(q) / np.linalg.norm(q))  # w, x, y, z
        extra = draw(st.lists(finite, min_size=9, max_size=9)) if cols == 17 else []
        rows.append(p + q + extra)
    return t, rows, cols


GT_MUTATIONS = ("none", "quat_scale", "nonfinite", "columns", "swap", "word", "garbage", "empty",
                "cut_mid_row")  # fmt: skip


@FUZZ
@given(gt=gt_rows(), mutation=st.sampled_from(GT_MUTATIONS), data=st.data())
def test_fuzz_groundtruth_csv(gt, mutation, data):
    """Ground truth CSV, 8 (TUM-VI mocap0) and 17 (EuRoC state estimate) columns."""
    from ffinit_core.io.groundtruth import read_groundtruth_csv

    t, rows, cols = gt
    CASES[f"ground truth CSV ({cols} columns)"] += 1
    lines = ["#t,p,q,..."] + [
        f"{ti}," + ",".join(fmt(v) for v in r) for ti, r in zip(t, rows, strict=True)
    ]
    k = data.draw(st.integers(0, len(t) - 1))
    line = k + 2
    with scratch() as d:
        path = d / "data.csv"

        def read():
            return read_groundtruth_csv(path)

        if mutation == "none":
            path.write_text("\n".join(lines) + "\n")
            g = read()
            arr = np.asarray(rows)
            assert g.t_ns.tolist() == t and np.array_equal(g.p_G_I, arr[:, :3])
            q_xyzw = np.concatenate([arr[:, 4:7], arr[:, 3:4]], axis=1)
            assert np.allclose(g.q_G_I, q_xyzw, atol=1e-12)
            if cols == 17:
                assert np.array_equal(g.v_G_I, arr[:, 7:10])
            return
        cells = lines[line - 1].split(",")
        if mutation == "quat_scale":
            s = data.draw(st.one_of(st.floats(0.0, 0.98), st.floats(1.02, 100.0)))
            cells[4:8] = [fmt(float(v) * s) for v in cells[4:8]]
        elif mutation == "nonfinite":
            cells[data.draw(st.integers(1, cols - 1))] = data.draw(
                st.sampled_from(["nan", "inf", "-inf"])
            )
        elif mutation == "columns":
            want = data.draw(st.sampled_from([c for c in (2, 7, 9, 16, 18) if c != cols]))
            cells = (cells + ["0"] * want)[:want]  # cut or padded to a count that is not 8 / 17
        elif mutation == "swap":
            if len(t) < 2:
                return
            k = max(k, 1)
            line = k + 2
            cells = lines[line - 1].split(",")
            cells[0] = str(t[k - 1])
        elif mutation == "word":
            cells[data.draw(st.integers(1, cols - 1))] = data.draw(
                st.sampled_from(["abc", "", "1e5e5"])
            )
        elif mutation == "cut_mid_row":
            lines = lines[:line]
            cells = cells[: data.draw(st.integers(2, cols - 1))]
        if mutation == "garbage":
            path.write_bytes(data.draw(garbage))
            expect_error(read, path)
            return
        if mutation == "empty":
            path.write_text("")
            expect_error(read, path)
            return
        lines[line - 1] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
        expect_error(read, path, line)


# ----------------------------------------------------------------------------- TUM
TUM_MUTATIONS = ("none", "comma", "swap", "nonfinite", "columns", "garbage", "empty", "huge_time",
                 "word")  # fmt: skip


@FUZZ
@given(
    n=st.integers(1, 8),
    t0=st.integers(0, 10**18),
    mutation=st.sampled_from(TUM_MUTATIONS),
    data=st.data(),
)
def test_fuzz_tum(n, t0, mutation, data):
    """TUM trajectory files (seconds, space or comma separated) through read_tum."""
    from ffinit_core.io.trajectory import read_tum, write_tum

    CASES["TUM trajectory"] += 1
    t = np.asarray([t0 + k * 1_234_567 for k in range(n)], dtype=np.int64)
    p = np.asarray(
        data.draw(st.lists(st.lists(finite, min_size=3, max_size=3), min_size=n, max_size=n))
    )
    q = Rotation.random(n, random_state=n).as_quat().reshape(n, 4)
    k = data.draw(st.integers(0, n - 1))
    line = k + 2
    with scratch() as d:
        path = d / "traj.txt"
        write_tum(path, t, p, q)
        lines = path.read_text().splitlines()

        def read():
            return read_tum(path)

        if mutation in ("none", "comma"):
            if mutation == "comma":
                path.write_text("\n".join(ln.replace(" ", ",") for ln in lines) + "\n")
            tt, pp, qq = read()
            assert np.array_equal(tt, t)  # exact ns through 9-decimal seconds
            assert np.allclose(pp, p, atol=1e-9) and np.allclose(qq, q, atol=1e-9)
            return
        cells = lines[line - 1].split()
        if mutation == "swap":
            if n < 2:
                return
            k = max(k, 1)
            line = k + 2
            cells = lines[line - 1].split()
            cells[0] = lines[line - 2].split()[0]
        elif mutation == "nonfinite":
            cells[data.draw(st.integers(1, 7))] = data.draw(st.sampled_from(["nan", "inf"]))
        elif mutation == "columns":
            cells = (
                cells[: data.draw(st.sampled_from([1, 4, 7]))]
                if data.draw(st.booleans())
                else cells + ["1"]
            )
        elif mutation == "huge_time":
            cells[0] = data.draw(st.sampled_from(["1e400", "1e300", "99999999999.5", "-1e300"]))
        elif mutation == "word":
            cells[data.draw(st.integers(0, 7))] = data.draw(
                st.sampled_from(["abc", "1.2.3", "-", "."])
            )
        if mutation == "garbage":
            path.write_bytes(data.draw(garbage))
            expect_error(read, path)
            return
        if mutation == "empty":
            path.write_text("# t tx ty tz qx qy qz qw\n")
            expect_error(read, path)
            return
        lines[line - 1] = " ".join(cells)
        path.write_text("\n".join(lines) + "\n")
        expect_error(read, path, line)


# ----------------------------------------------------------------------------- spec.yaml
SPEC_FIELDS = ("name", "rig", "scene", "duration_s", "trajectory", "imu", "image", "seeds",
               "imu.noise", "imu.bias_scale", "seeds.motion", "trajectory.type",
               "trajectory.seed", "trajectory.start_s", "trajectory.period_s",
               "image.enabled", "image.exposure_ms", "image.noise", "unknown")  # fmt: skip
SPEC_BAD = st.one_of(
    st.sampled_from(["abc", -1, 1e9, None, [], [1, 2], {"a": 1}, True, float("nan"), "", 10**30]),
    st.text(max_size=4),
)


@FUZZ
@given(
    field=st.sampled_from(SPEC_FIELDS),
    value=SPEC_BAD,
    kind=st.sampled_from(["handheld", "figure_eight", "replay"]),
)
def test_fuzz_spec_yaml(field, value, kind):
    """A simulator spec.yaml (ffinit-sim, sample_data/<name>/spec.yaml) through load_spec and
    normalize_spec: a wrong value is a ConfigError naming the key, or it is accepted and the
    normalized spec holds it in its checked form."""
    import yaml

    from ffinit_core.sim.spec import load_spec, normalize_spec

    CASES["spec.yaml"] += 1
    spec = {"name": "fuzz", "rig": "tumvi", "scene": "room", "duration_s": 3.0,
            "trajectory": {"type": kind}, "imu": {"noise": True}, "seeds": {"motion": 1},
            "image": {"enabled": True}}  # fmt: skip
    if kind == "replay":
        spec["trajectory"]["gt_file"] = "gt.csv"
    if "." in field:
        top, sub = field.split(".")
        spec[top] = dict(spec[top], **{sub: value})
    else:
        spec[field] = value
    with scratch() as d:
        path = d / "spec.yaml"
        path.write_text(yaml.safe_dump(spec))
        try:
            out = normalize_spec(load_spec(path))
        except (DataError, ConfigError) as exc:
            assert "\n" not in str(exc)
            name = field.split(".")[-1]
            assert name in str(exc) or field.split(".")[0] in str(exc) or "spec" in str(exc), str(
                exc
            )
            return
        # accepted: the value must have been a valid one, stored checked
        assert normalize_spec(out) == out
        assert isinstance(out["duration_s"], float) and 0.5 <= out["duration_s"] <= 600
        assert all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                   for v in out["seeds"].values())  # fmt: skip
        assert out["rig"] == "tumvi" and out["scene"] == "room"


@FUZZ
@given(garbage_bytes=garbage)
def test_fuzz_spec_yaml_garbage(garbage_bytes):
    from ffinit_core.sim.spec import load_spec

    CASES["spec.yaml"] += 1
    with scratch() as d:
        path = d / "spec.yaml"
        path.write_bytes(garbage_bytes)
        expect_error(lambda: load_spec(path), path)


SEQ_SPEC_BAD = ("[1, 2]", "abc", "{name: [1], rig: {x: 1}}", "{image: 3}",
                "{image: {noise: true}}", "{image: {noise: true, electrons_per_dn: abc}}",
                "{rig: euroc, image: {noise: true, electrons_per_dn: 1, read_noise_dn: -1}}",
                "\xff")  # fmt: skip


@pytest.mark.parametrize("text", SEQ_SPEC_BAD)
def test_sequence_spec_yaml_is_checked_where_it_is_read(tmp_path, text):
    """The spec.yaml beside a rendered mav0 is what the emulator reads its noise from: a bad
    one is an error naming it when the sequence is read, not a KeyError in an attempt."""
    from ffinit_core.io.asl import read_sequence

    CASES["spec.yaml"] += 1
    root = write_tiny_asl(tmp_path / "seq", 2, 16, 16, False)
    (root / "spec.yaml").write_text(text)
    expect_error(lambda: read_sequence(root), root / "spec.yaml")


# ----------------------------------------------------------------------------- prediction cache
NPZ_MUTATIONS = ("none", "truncate", "flip", "garbage", "empty", "drop_member", "key_json",
                 "shape", "negative_conf", "nan_points")  # fmt: skip


@FUZZ
@given(
    n=st.integers(1, 3),
    hw=st.tuples(st.integers(2, 6), st.integers(2, 6)),
    mutation=st.sampled_from(NPZ_MUTATIONS),
    data=st.data(),
)
def test_fuzz_prediction_cache_npz(n, hw, mutation, data):
    """A prediction-cache entry (.npz) through read_entry: a damaged entry is reported (a
    problem, then recomputed by CachedModel), an intact one reads back bit for bit."""
    import io
    import zipfile

    from ffinit_core.camera import PinholeGrid
    from ffinit_core.models.base import Prediction
    from ffinit_core.models.cache import cache_key, read_entry, write_entry

    CASES["prediction cache .npz"] += 1
    h, w = hw
    rng = np.random.default_rng(n * 100 + h * 10 + w)
    points = rng.normal(size=(n, h, w, 3)).astype(np.float32)
    conf = rng.uniform(0.1, 5.0, size=(n, h, w)).astype(np.float32)
    grid = PinholeGrid("fuzz", w, h, float(w), float(w), w / 2, h / 2)
    key = cache_key("emulator:vggt", grid, np.arange(n) * 50_000_000)
    with scratch() as d:
        path = d / "entry.npz"
        write_entry(path, key, Prediction(points, conf, "emulator:vggt", {}), None)
        raw = path.read_bytes()
        if mutation == "none":
            e = read_entry(path)
            assert e.ok and e.key == key
            assert np.array_equal(e.prediction.points_C0, points)
            assert np.array_equal(e.prediction.conf, conf)
            return
        if mutation in ("truncate", "flip", "garbage", "empty"):
            if mutation == "truncate":
                raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
            elif mutation == "flip":
                b = bytearray(raw)
                pos = data.draw(st.integers(0, len(b) - 1))
                b[pos] ^= data.draw(st.integers(1, 255))
                raw = bytes(b)
            elif mutation == "garbage":
                raw = data.draw(st.binary(max_size=500))
            else:
                raw = b""
            path.write_bytes(raw)
            e = read_entry(path)
            if e.ok:  # a flipped byte the zip format does not read (padding, a comment field)
                assert e.key == key
                assert np.array_equal(e.prediction.points_C0, points)
                assert np.array_equal(e.prediction.conf, conf)
            else:
                assert e.problem and e.prediction is None
            return
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        if mutation == "drop_member":
            del arrays[
                data.draw(st.sampled_from(["points_C0", "conf", "key_json", "model", "meta_json"]))
            ]
        elif mutation == "key_json":
            arrays["key_json"] = np.array(data.draw(st.sampled_from(["{", "[]", "3", "null"])))
        elif mutation == "shape":
            arrays["points_C0"] = arrays["points_C0"][:, :-1]
        elif mutation == "negative_conf":
            arrays["conf"] = arrays["conf"].copy()
            arrays["conf"].flat[data.draw(st.integers(0, arrays["conf"].size - 1))] = data.draw(
                st.sampled_from([-1.0, float("nan"), float("inf")])
            )
        elif mutation == "nan_points":
            arrays["points_C0"] = arrays["points_C0"].copy()
            arrays["points_C0"].flat[data.draw(st.integers(0, arrays["points_C0"].size - 1))] = (
                np.nan
            )
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path.write_bytes(buf.getvalue())
        assert zipfile.is_zipfile(path)
        e = read_entry(path)
        assert not e.ok and e.prediction is None and e.problem, mutation


# ----------------------------------------------------------------------------- ROS1 bags
@pytest.fixture(scope="module")
def small_bag(tmp_path_factory) -> Path | None:
    pytest.importorskip("rosbags")
    from ffinit_core.io.rosbag import export_bag

    d = tmp_path_factory.mktemp("fuzzbag")
    root = write_tiny_asl(d / "seq", 3, 16, 12, False)
    return export_bag(root, d / "clip.bag")


def test_fuzz_ros1_bag(small_bag):
    """A ROS1 bag, truncated, byte-flipped or replaced by garbage, through import_bag: an error
    naming the bag, or an import identical to the intact bag's."""
    from ffinit_core.io.rosbag import import_bag

    @FUZZ
    @given(mutation=st.sampled_from(["truncate", "flip", "garbage", "empty"]), data=st.data())
    def run(mutation, data):
        CASES["ROS1 bag"] += 1
        raw = small_bag.read_bytes()
        if mutation == "truncate":
            raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
        elif mutation == "flip":
            b = bytearray(raw)
            pos = data.draw(st.integers(0, len(b) - 1))
            b[pos] ^= data.draw(st.integers(1, 255))
            raw = bytes(b)
        elif mutation == "garbage":
            raw = data.draw(st.binary(max_size=600))
        else:
            raw = b""
        with scratch() as d:
            bag = d / "bad.bag"
            bag.write_bytes(raw)
            ref = import_bag(small_bag, d / "ref")

            def imported():
                return import_bag(bag, d / "out")

            def same(_report) -> None:
                for f in sorted((d / "ref").rglob("*")):
                    if f.is_file():
                        g = d / "out" / f.relative_to(d / "ref")
                        assert g.read_bytes() == f.read_bytes(), (
                            f"{g} differs from the intact import"
                        )
                assert ref.images == _report.images

            if mutation == "flip":
                # ROS1 bags carry no checksum: a flipped byte inside a message payload is a
                # different, valid value (undetectable; docs/reliability.md). What must hold:
                # no escape, and a complete import or none.
                try:
                    imported()
                except (DataError, ConfigError) as exc:
                    assert "\n" not in str(exc) and str(bag) in str(exc), str(exc)
            else:
                reject_or_truth(imported, bag, same)
            leftovers = [p.name for p in d.iterdir() if "partial" in p.name]
            assert not leftovers, leftovers  # a failed import leaves no half folder

    run()


# ----------------------------------------------------------------------------- the CLI boundary
def test_cli_reports_a_fuzzed_reader_error_in_one_line_exit_2(tmp_path, capsys):
    """What the readers raise reaches the user as one line and exit 2 (no traceback)."""
    from app import cli_run

    root = write_tiny_asl(tmp_path / "seq", 3, 16, 16, False)
    imu = root / "mav0" / "imu0" / "data.csv"
    lines = imu.read_text().splitlines()
    lines[3] = lines[3].split(",")[0] + ",0,0,nan,0,0,9.81"
    imu.write_text("\n".join(lines) + "\n")
    assert cli_run.main(["--seq", str(root), "--t", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(imu) in err[0] and "line 4" in err[0], err
    assert "finite numbers" in err[0] and "Traceback" not in err[0]
