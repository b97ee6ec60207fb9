"""Registry entries of the sensor rigs: nominal geometry (``rig``), the IMU (``imu``) and the
calibration error the estimator does not know (``calib``). Plain data (world/registry.py)."""

from __future__ import annotations

import numpy as np

from ffinit_core.world.registry import Entry

TUMVI_CALIB = (
    "TUM-VI 512 calibration, Kalibr camchain-imucam (../shared/data/calib/"
    "tumvi_512_camchain-imucam.yaml; TUM Visual-Inertial Dataset, CC BY 4.0)"
)
EUROC_CALIB = "EuRoC MAV cam0/sensor.yaml (../shared/data/euroc_v101_static/mav0/cam0)"
EUROC_IMU = "EuRoC MAV imu0/sensor.yaml (ADIS16448; ../shared/data/euroc_v101_static)"
TUMVI_IMU = (
    "TUM-VI imu0 (BMI160) Kalibr imu.yaml values, the comment of ../shared/data/"
    "calib/tumvi_512_camchain-imucam.yaml"
)
RS_D455 = (
    "OpenVINS config/rs_d455/kalibr_imu_chain.yaml (rpng/open_vins @ 6948812), the "
    "Allan-plot values it lists before inflating them (ar_table_dataset)"
)
RS_D455_CAM = "OpenVINS config/rs_d455/kalibr_imucam_chain.yaml (rpng/open_vins @ 6948812)"
BASALT_TUMVI = (
    "basalt data/tumvi_512_eucm_calib.json (VladyslavUsenko/basalt @ 0cef943), "
    "calibrated on the TUM-VI calibration sequences"
)
BASALT_EUROC = "basalt data/euroc_eucm_calib.json (VladyslavUsenko/basalt @ 0cef943)"
D435I_REPORT = (
    "a D435i's (BMI055) librealsense IMU calibration.json, librealsense issue "
    "#6030 (2020-03-12); D455 and D435i carry the same Bosch BMI055, and a D455 "
    "ships with zero IMU bias in its factory calibration (librealsense #11199), "
    "so the biases a calibration finds stay in its data"
)

_TUMVI_T_CAM_IMU = (
    (-0.9995250378696743, 0.029615343885863205, -0.008522328211654736, 0.04727988224914392),
    (0.0075019185074052044, -0.03439736061393144, -0.9993800792498829, -0.047443232143367084),
    (-0.02989013031643309, -0.998969345370175, 0.03415885127385616, -0.0681999605066297),
    (0.0, 0.0, 0.0, 1.0),
)
_EUROC_T_BS = (
    (0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975),
    (0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768),
    (-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949),
    (0.0, 0.0, 0.0, 1.0),
)


def _inverse(T: tuple) -> tuple:
    """The inverse of a rigid 4x4 transform, as nested tuples."""
    return tuple(tuple(float(v) for v in row) for row in np.linalg.inv(np.array(T)))


#: D455-like T_I_C: optical axis along the IMU's x (camera x = -y_I, y = -z_I); the offset is
#: the rs_d455 Kalibr one (p_I_C = [0.0276, 0.0033, 0.0235] m in its camera-aligned IMU frame)
#: expressed in this IMU frame.
_D455_T_I_C = (
    (0.0, 0.0, 1.0, 0.0234953),
    (-1.0, 0.0, 0.0, -0.0276028),
    (0.0, -1.0, 0.0, -0.0032787),
    (0.0, 0.0, 0.0, 1.0),
)


def _rig() -> list[Entry]:
    S, A = "sourced", "assumed"
    d455 = (
        "D455 RGB (OV9782, global shutter) at 640x480: the data sheet's 90 x 65 deg at "
        "1280x800 gives f = 640 px there, the 640x480 mode scales the 800 rows by 0.6: "
        "f ~ 384 (OpenVINS's calibrated 848x480 D455, f 416.9 / 414.9 = 0.98 of the same "
        "derivation, agrees); no distortion (assumed)"
    )
    return [
        Entry("rig.camera_model", "tumvi", "equidistant", "", S, TUMVI_CALIB, "cam0 model"),
        Entry("rig.camera_model", "euroc", "pinhole-radtan", "", S, EUROC_CALIB, "cam0 model"),
        Entry("rig.camera_model", "d455", "pinhole", "", A, d455, "cam0 model"),
        Entry("rig.resolution", "tumvi", (512, 512), "px", S, TUMVI_CALIB, "width, height"),
        Entry("rig.resolution", "euroc", (752, 480), "px", S, EUROC_CALIB, "width, height"),
        Entry("rig.resolution", "d455", (640, 480), "px", S, d455, "width, height"),
        Entry("rig.intrinsics", "tumvi",
              (190.97847715128717, 190.9733070521226, 254.93170605935475, 256.8974428996504),
              "px", S, TUMVI_CALIB, "fx, fy, cx, cy (the nominal calibration)"),
        Entry("rig.intrinsics", "euroc", (458.654, 457.296, 367.215, 248.375), "px", S,
              EUROC_CALIB, "fx, fy, cx, cy (the nominal calibration)"),
        Entry("rig.intrinsics", "d455", (385.0, 385.0, 320.0, 240.0), "px", S, d455,
              "fx, fy, cx, cy (the nominal calibration)"),
        Entry("rig.distortion", "tumvi",
              (0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202,
               0.00020293673591811182), "", S, TUMVI_CALIB, "equidistant k1..k4"),
        Entry("rig.distortion", "euroc", (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05),
              "", S, EUROC_CALIB, "radtan k1, k2, p1, p2"),
        Entry("rig.distortion", "d455", (), "", A, d455, "none"),
        Entry("rig.T_I_C", "tumvi", _inverse(_TUMVI_T_CAM_IMU), "m", S, TUMVI_CALIB +
              " (its T_cam_imu inverted)", "camera -> IMU"),
        Entry("rig.T_I_C", "euroc", _EUROC_T_BS, "m", S, EUROC_CALIB,
              "camera -> IMU (T_BS: the EuRoC body frame is the IMU)"),
        Entry("rig.T_I_C", "d455", _D455_T_I_C, "m", S,
              "rotation: a D455-like frame convention (assumed: optical axis along the IMU's "
              f"x); offset: {RS_D455_CAM}", "camera -> IMU"),
        Entry("rig.camera_rate_hz", "tumvi", 20.0, "Hz", S, TUMVI_CALIB + "; TUM-VI paper",
              "cam0 frame rate"),
        Entry("rig.camera_rate_hz", "euroc", 20.0, "Hz", S, EUROC_CALIB, "cam0 frame rate"),
        Entry("rig.camera_rate_hz", "d455", 30.0, "Hz", S,
              "the paper (l.582: RGB at 30 Hz, IMU at 200 Hz)", "cam0 frame rate"),
        Entry("rig.imu_rate_hz", "*", 200.0, "Hz", S,
              "the datasets' imu0 (EuRoC, TUM-VI) and the paper (D455)", "IMU sample rate"),
    ]  # fmt: skip


def _imu() -> list[Entry]:
    S, M = "sourced", "measured"
    dens = (1e-5, 1e-2)
    out = []
    for scope, (gn, gw, an, aw), src in (
        ("tumvi", (1.6e-4, 2.2e-5, 2.8e-3, 8.6e-4), TUMVI_IMU),
        ("euroc", (1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3), EUROC_IMU),
        ("d455", (1.0272083263292572e-4, 1.1106223553679963e-06, 1.0382453726199955e-3,
                  4.132785219723178e-05), RS_D455),
    ):  # fmt: skip
        out += [
            Entry(
                "imu.gyro_noise",
                scope,
                gn,
                "rad/s/sqrt(Hz)",
                S,
                src,
                "gyroscope white noise density",
                (3e-5, 1e-3),
            ),
            Entry(
                "imu.gyro_walk",
                scope,
                gw,
                "rad/s^2/sqrt(Hz)",
                S,
                src,
                "gyroscope bias random walk",
                (1e-7, 1e-4),
            ),
            Entry(
                "imu.accel_noise",
                scope,
                an,
                "m/s^2/sqrt(Hz)",
                S,
                src,
                "accelerometer white noise density",
                (3e-4, 1e-2),
            ),
            Entry(
                "imu.accel_walk",
                scope,
                aw,
                "m/s^3/sqrt(Hz)",
                S,
                src,
                "accelerometer bias random walk",
                dens,
            ),
        ]
    v101 = "../shared/data/euroc_gt/V1_01_easy.csv, first row (ffinit_core/sim/imu_synth.py)"
    out += [
        Entry("imu.bias_from_groundtruth", "euroc", True, "", M,
              "the replayed EuRoC ground truth's b_g / b_a columns (../shared/data/euroc_gt/"
              "*.csv), interpolated at every IMU sample (ffinit_core/sim/imu_synth.py)",
              "biases follow the replayed file's (when it has bias columns)"),
        Entry("imu.bias_from_groundtruth", "*", False, "", S,
              "TUM-VI's mocap files and the D455 figure-eights carry no biases",
              "biases follow the replayed file's (when it has bias columns)"),
        Entry("imu.gyro_bias", "tumvi",
              (-7.403817898158015e-05, 2.4090695654577384e-06, -1.847724206614636e-05),
              "rad/s", S, BASALT_TUMVI + ": calib_gyro_bias, the bias left in the dataset's "
              "calibrated IMU data (basalt's EuRoC file, from raw data, finds EuRoC's 0.08 "
              "rad/s)", "initial gyroscope bias (a constant of the device)", (0.0, 0.1)),
        Entry("imu.accel_bias", "tumvi",
              (-0.0011791549110128743, -0.007714616665106584, 6.733124206236036e-05), "m/s^2",
              S, BASALT_TUMVI + ": calib_accel_bias", "initial accelerometer bias", (0.0, 0.3)),
        Entry("imu.gyro_bias", "euroc", (-0.00224703, 0.0215352, 0.0770299), "rad/s", M,
              v101 + "; used when the replayed file has no bias columns",
              "initial gyroscope bias", (0.0, 0.1)),
        Entry("imu.accel_bias", "euroc", (-0.0180115, 0.0659796, 0.0309774), "m/s^2", M,
              v101 + "; used when the replayed file has no bias columns",
              "initial accelerometer bias", (0.0, 0.3)),
        Entry("imu.gyro_bias", "d455",
              (-0.0012983011651379107, -0.0012028620427323353, 4.881655968290166e-05),
              "rad/s", S, D435I_REPORT, "initial gyroscope bias (one device: every sequence)",
              (0.0, 0.1)),
        Entry("imu.accel_bias", "d455",
              (-0.03024129862536047, -0.1153773358162399, 0.08777283557915627), "m/s^2", S,
              D435I_REPORT, "initial accelerometer bias (one device: every sequence)",
              (0.0, 0.3)),
    ]  # fmt: skip
    return out


def _calib() -> list[Entry]:
    M, S, A = "measured", "sourced", "assumed"
    two = (
        "the difference of two published calibrations of the same rig: the world renders "
        "with {b}, the estimator gets {a}"
    )
    eu = two.format(b=BASALT_EUROC, a=EUROC_CALIB)
    tu = two.format(b=BASALT_TUMVI, a=TUMVI_CALIB)
    near = " (near the image centre, where the eucm and the dataset's models agree)"
    d455_rot = (
        f"{RS_D455_CAM}: Kalibr's camera-IMU rotation of a D455 is 0.48 deg from the "
        "axis-aligned design the factory calibration reports (the estimator's)"
    )
    none = "no source for this rig: 0 (a sweep explores it)"
    return [
        Entry("calib.rotation_error_deg", "euroc", (-0.19975254, -0.2790707, -0.00035106),
              "deg", M, eu, "true R_I_C = nominal R_I_C Exp(this), a rotation vector in the "
              "camera frame", (0.0, 1.0)),
        Entry("calib.rotation_error_deg", "tumvi", (0.03330793, -0.00095355, 0.00753328), "deg",
              M, tu, "true R_I_C = nominal R_I_C Exp(this), camera frame", (0.0, 1.0)),
        Entry("calib.rotation_error_deg", "d455", (-0.04252805, 0.22329583, 0.42077209), "deg",
              S, d455_rot, "true R_I_C = nominal R_I_C Exp(this), camera frame", (0.0, 1.0)),
        Entry("calib.translation_error_m", "euroc", (0.00486536, -0.00426195, -0.00467161),
              "m", M, eu, "true p_I_C = nominal p_I_C + this (IMU frame)", (0.0, 0.02)),
        Entry("calib.translation_error_m", "tumvi", (-9.38875290e-05, -2.91898190e-04,
              -1.63417433e-03), "m", M, tu, "true p_I_C = nominal p_I_C + this", (0.0, 0.02)),
        Entry("calib.translation_error_m", "d455", (0.0, 0.0, 0.0), "m", A, none,
              "true p_I_C = nominal p_I_C + this", (0.0, 0.02)),
        Entry("calib.focal_error_rel", "euroc", (0.0046022633960778325, 0.004612115139752682),
              "", M, eu + near, "true fx, fy = nominal x (1 + this)", (0.0, 0.01)),
        Entry("calib.focal_error_rel", "tumvi", (0.0008876456345414674, 0.0008284015674628886),
              "", M, tu + near, "true fx, fy = nominal x (1 + this)", (0.0, 0.01)),
        Entry("calib.focal_error_rel", "d455", (0.0, 0.0), "", A, none,
              "true fx, fy = nominal x (1 + this)", (0.0, 0.01)),
        Entry("calib.principal_point_error_px", "euroc", (-1.3212838690384956,
              0.9599986975244406), "px", M, eu, "true cx, cy = nominal + this", (0.0, 3.0)),
        Entry("calib.principal_point_error_px", "tumvi", (0.026871094089557346,
              -0.015896443655947223), "px", M, tu, "true cx, cy = nominal + this", (0.0, 3.0)),
        Entry("calib.principal_point_error_px", "d455", (0.0, 0.0), "px", A, none,
              "true cx, cy = nominal + this", (0.0, 3.0)),
        Entry("calib.time_offset_ms", "euroc", 0.0, "ms", S,
              "the VI-Sensor triggers cam0 and the IMU in hardware (EuRoC paper); "
              f"{BASALT_EUROC}: cam_time_offset_ns 0", "true image time = stamp + this "
              "(Kalibr's timeshift_cam_imu)", (-5.0, 5.0)),
        Entry("calib.time_offset_ms", "tumvi", 0.0, "ms", S,
              "cameras and IMU time-synchronized in hardware (TUM-VI paper, Schubert et al. "
              f"2018); {BASALT_TUMVI}: cam_time_offset_ns 0", "true image time = stamp + this",
              (-5.0, 5.0)),
        Entry("calib.time_offset_ms", "d455", 2.524377913673846, "ms", S,
              f"{RS_D455_CAM}: timeshift_cam_imu 0.00252 s (Kalibr, a D455); the estimator "
              "gets 0 (the device's own timestamps)", "true image time = stamp + this",
              (-5.0, 5.0)),
    ]  # fmt: skip


ENTRIES: list[Entry] = _rig() + _imu() + _calib()
