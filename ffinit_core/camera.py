"""Camera models of the raw sensors and the ideal pinhole *model grid* (DESIGN.md §5).

Raw cameras (``CameraModel``): pinhole with radial-tangential distortion (EuRoC), equidistant
/ Kannala-Brandt fisheye (TUM-VI) and plain pinhole. Pixel coordinates follow OpenCV: the
centre of pixel (i, j) is at (u=j, v=i).

The model grid (``PinholeGrid``) is the ideal pinhole camera on which the point-map model and
the whole initializer run. The authors pin it per dataset (``MODEL_GRID_PROFILES``); other
cameras get one from the recipe in ``derive_model_grid``. ``PinholeGrid.remap`` resamples a
raw image onto the grid: each grid pixel is unprojected with the grid K and projected with the
raw model, so geometry on the grid is exactly the raw camera's geometry.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ffinit_core.errors import ConfigError, DataError

if TYPE_CHECKING:  # pragma: no cover
    from ffinit_core.types import Sequence

CAMERA_MODELS = ("pinhole-radtan", "equidistant", "pinhole")
_log = logging.getLogger("ffinit.camera")
_NEWTON_ITERS = 30
_NEWTON_TOL = 1e-14


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A raw camera: model in CAMERA_MODELS, image size, intrinsics [fx, fy, cx, cy] in px,
    distortion (radtan [k1, k2, p1, p2]; equidistant [k1, k2, k3, k4]; pinhole: none)."""

    model: str
    width: int
    height: int
    intrinsics: np.ndarray
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise ConfigError("camera.model", self.model, f"one of {list(CAMERA_MODELS)}")
        intr = np.asarray(self.intrinsics, dtype=np.float64).reshape(-1)
        dist = np.asarray(self.distortion, dtype=np.float64).reshape(-1)
        if intr.shape != (4,) or not np.all(np.isfinite(intr)) or intr[0] <= 0 or intr[1] <= 0:
            raise ConfigError("camera.intrinsics", intr.tolist(), "[fx, fy, cx, cy], fx, fy > 0")
        n_dist = {"pinhole-radtan": 4, "equidistant": 4, "pinhole": 0}[self.model]
        if self.model == "pinhole" and dist.size and np.any(dist != 0):
            raise ConfigError("camera.distortion", dist.tolist(), "no distortion for pinhole")
        if self.model == "pinhole":
            dist = np.zeros(0)
        if dist.shape != (n_dist,) or not np.all(np.isfinite(dist)):
            raise ConfigError("camera.distortion", dist.tolist(), f"{n_dist} finite coefficients")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ConfigError("camera.resolution", (self.width, self.height), "positive size")
        object.__setattr__(self, "intrinsics", intr)
        object.__setattr__(self, "distortion", dist)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def K(self) -> np.ndarray:
        fx, fy, cx, cy = self.intrinsics
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def key(self) -> tuple:
        """Hashable identity (model, size, intrinsics, distortion) for caches."""
        return (
            self.model,
            self.width,
            self.height,
            tuple(self.intrinsics.tolist()),
            tuple(self.distortion.tolist()),
        )

    def __eq__(self, other: object) -> bool:
        # Value equality (numpy fields defeat the dataclass default).
        return isinstance(other, CameraModel) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    def describe(self) -> str:
        fx, fy, cx, cy = self.intrinsics
        return (
            f"{self.model} {self.width}x{self.height} "
            f"K=[{fx:.6g}, {fy:.6g}, {cx:.6g}, {cy:.6g}] D={self.distortion.tolist()}"
        )

    # ------------------------------------------------------------------ projection
    def project(self, P_C: np.ndarray) -> np.ndarray:
        """Pixels [N,2] of camera-frame points P_C [N,3]; NaN where the point cannot be imaged
        (behind a perspective camera, or at the fisheye's optical-axis antipode)."""
        P = np.asarray(P_C, dtype=np.float64).reshape(-1, 3)
        if self.model == "equidistant":
            xd = self._distort_fisheye(P)
        else:
            z = P[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                xy = P[:, :2] / z[:, None]
            xy[z <= 0] = np.nan
            xd = self._distort_radtan(xy) if self.model == "pinhole-radtan" else xy
        fx, fy, cx, cy = self.intrinsics
        return np.stack([fx * xd[:, 0] + cx, fy * xd[:, 1] + cy], axis=-1)

    def unproject(self, px: np.ndarray) -> np.ndarray:
        """Rays [N,3] with z = 1 through pixels px [N,2]. Fisheye pixels seen at 90 degrees or
        more from the optical axis have no z = 1 ray: NaN there (use ``unproject_unit``)."""
        b = self.unproject_unit(px)
        with np.errstate(divide="ignore", invalid="ignore"):
            rays = b / b[:, 2:3]
        rays[~(b[:, 2] > 1e-12)] = np.nan
        return rays

    def unproject_unit(self, px: np.ndarray) -> np.ndarray:
        """Unit bearing vectors [N,3] through pixels px [N,2], also beyond 90 degrees for a
        fisheye; NaN for pixels the distortion model cannot reach (outside the image circle)."""
        uv = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        fx, fy, cx, cy = self.intrinsics
        xd = np.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy], axis=-1)
        if self.model == "equidistant":
            return self._undistort_fisheye(xd)
        xy = self._undistort_radtan(uv, xd) if self.model == "pinhole-radtan" else xd
        rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    # ------------------------------------------------------------------ radtan
    def _distort_radtan(self, xy: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2 = self.distortion
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + k1 * r2 + k2 * r2 * r2
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def _radtan_jacobian(self, xy: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2 = self.distortion
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + k1 * r2 + k2 * r2 * r2
        d_radial = 2.0 * k1 + 4.0 * k2 * r2  # d radial / d(x or y) = d_radial * (x or y)
        J = np.empty((xy.shape[0], 2, 2))
        J[:, 0, 0] = radial + x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
        J[:, 0, 1] = x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        J[:, 1, 0] = x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
        J[:, 1, 1] = radial + y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
        return J

    def _undistort_radtan(self, uv: np.ndarray, xd: np.ndarray) -> np.ndarray:
        # OpenCV's fixed-point iteration gives the start; its default criteria stop far from
        # 1e-6 px at EuRoC's corners, so Newton on the closed-form model finishes the job.
        xy = cv2.undistortPoints(
            uv.reshape(-1, 1, 2),
            self.K,
            self.distortion,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10),
        ).reshape(-1, 2)
        xy = np.where(np.isfinite(xy), xy, xd)
        for _ in range(_NEWTON_ITERS):
            res = self._distort_radtan(xy) - xd
            step = np.linalg.solve(self._radtan_jacobian(xy), res[:, :, None])[:, :, 0]
            xy = xy - step
            if np.nanmax(np.abs(step), initial=0.0) < _NEWTON_TOL:
                break
        # Beyond the fold of the polynomial there is no inverse: say so instead of guessing.
        xy[~(np.linalg.norm(self._distort_radtan(xy) - xd, axis=1) < 1e-9)] = np.nan
        return xy

    # ------------------------------------------------------------------ equidistant
    def _theta_d(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.distortion
        t2 = theta * theta
        return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def _distort_fisheye(self, P: np.ndarray) -> np.ndarray:
        r = np.hypot(P[:, 0], P[:, 1])
        theta = np.arctan2(r, P[:, 2])
        td = self._theta_d(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 1e-15, td / r, 1.0 / P[:, 2])
        xd = P[:, :2] * scale[:, None]
        xd[(r <= 1e-15) & (P[:, 2] <= 0)] = np.nan
        return xd

    def fisheye_theta_max(self) -> float:
        """Largest angle from the optical axis up to which theta_d(theta) increases: pixels
        beyond theta_d(theta_max) lie outside the lens model's image circle."""
        if "theta_max" not in self._cache:
            k1, k2, k3, k4 = self.distortion
            theta = np.linspace(0.0, math.pi, 20001)
            t2 = theta * theta
            dtd = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            bad = np.nonzero(dtd <= 0)[0]
            self._cache["theta_max"] = float(theta[bad[0] - 1]) if bad.size else math.pi
        return self._cache["theta_max"]

    def _undistort_fisheye(self, xd: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.distortion
        td = np.hypot(xd[:, 0], xd[:, 1])
        theta_max = self.fisheye_theta_max()
        outside = td > self._theta_d(np.array([theta_max]))[0]
        theta = np.minimum(td, theta_max)
        for _ in range(_NEWTON_ITERS):
            t2 = theta * theta
            dtd = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            step = (self._theta_d(theta) - td) / dtd
            theta = np.clip(theta - step, 0.0, theta_max)
            if np.max(np.abs(step[~outside]), initial=0.0) < _NEWTON_TOL:
                break
        with np.errstate(divide="ignore", invalid="ignore"):
            direction = np.where(td[:, None] > 1e-15, xd / td[:, None], 0.0)
        s = np.sin(theta)[:, None]
        bearing = np.concatenate([direction * s, np.cos(theta)[:, None]], axis=1)
        bearing[outside] = np.nan
        return bearing


@dataclass(frozen=True, eq=False)
class PinholeGrid:
    """The model grid: an ideal pinhole camera of width x height px, K = [fx, fy, cx, cy].

    Remap maps from raw cameras are cached per raw camera (``CameraModel.key()``).
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    _maps: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def intrinsics(self) -> np.ndarray:
        return np.array([self.fx, self.fy, self.cx, self.cy])

    def describe(self) -> str:
        """One line, printable: the profile a user can pin."""
        return (
            f"model grid {self.name!r}: {self.width}x{self.height}, "
            f"K = [{self.fx!r}, {self.fy!r}, {self.cx!r}, {self.cy!r}]"
        )

    def __str__(self) -> str:
        return self.describe()

    def project(self, P_C: np.ndarray) -> np.ndarray:
        """Pixels [N,2] of points P_C [N,3] (NaN behind the camera)."""
        P = np.asarray(P_C, dtype=np.float64).reshape(-1, 3)
        z = P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * P[:, 0] / z + self.cx, self.fy * P[:, 1] / z + self.cy], -1)
        uv[z <= 0] = np.nan
        return uv

    def unproject(self, px: np.ndarray) -> np.ndarray:
        """Rays [N,3] with z = 1 through pixels px [N,2]."""
        uv = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        x = (uv[:, 0] - self.cx) / self.fx
        y = (uv[:, 1] - self.cy) / self.fy
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def pixel_grid(self) -> np.ndarray:
        """All grid pixel centres [H*W, 2] (u, v), row-major."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        return np.stack([u.ravel(), v.ravel()], axis=-1).astype(np.float64)

    def remap_maps(self, raw: CameraModel) -> tuple[np.ndarray, np.ndarray]:
        """float32 maps [H,W] for cv2.remap: where each grid pixel lies in the raw image."""
        key = raw.key()
        if key not in self._maps:
            uv_raw = raw.project(self.unproject(self.pixel_grid()))
            uv_raw = np.where(np.isfinite(uv_raw), uv_raw, -1e6)  # out of image: border value
            map_x = uv_raw[:, 0].reshape(self.height, self.width).astype(np.float32)
            map_y = uv_raw[:, 1].reshape(self.height, self.width).astype(np.float32)
            self._maps[key] = (map_x, map_y)
        return self._maps[key]

    def remap(
        self, img: np.ndarray, raw: CameraModel, interpolation: int = cv2.INTER_LINEAR
    ) -> np.ndarray:
        """Resample a raw image [h,w] (any dtype cv2.remap takes) onto the grid [H,W]."""
        if img.shape[:2] != (raw.height, raw.width):
            raise DataError(
                "<image>",
                None,
                f"an image of {raw.width}x{raw.height} px",
                f"{img.shape[1]}x{img.shape[0]}",
            )
        map_x, map_y = self.remap_maps(raw)
        return cv2.remap(img, map_x, map_y, interpolation, borderMode=cv2.BORDER_CONSTANT)

    def valid_mask(self, raw: CameraModel) -> np.ndarray:
        """bool [H,W]: grid pixels whose bilinear sample lies fully inside the raw image."""
        map_x, map_y = self.remap_maps(raw)
        return (map_x >= 0) & (map_y >= 0) & (map_x <= raw.width - 1) & (map_y <= raw.height - 1)


#: The authors' pinned model grids (DESIGN.md §5); tumvi serves the 512 and the 1024 images.
MODEL_GRID_PROFILES: dict[str, PinholeGrid] = {
    "euroc": PinholeGrid("euroc", 518, 280, 257.221205544979, 255.511586380005, 259.0, 140.0),
    "tumvi": PinholeGrid("tumvi", 518, 392, 309.816217031999, 309.817448030133, 259.0, 196.0),
}

GRID_WIDTH = 518
GRID_MULTIPLE = 14
FOCAL_ZOOM = 1.05


def is_dataset_rig(raw: CameraModel, dataset: str) -> bool:
    """True when raw is the cam0 a pinned profile was made for (EuRoC 752x480 radtan;
    TUM-VI 512x512 or 1024x1024 equidistant)."""
    if dataset == "euroc":
        return raw.model == "pinhole-radtan" and (raw.width, raw.height) == (752, 480)
    if dataset == "tumvi":
        return raw.model == "equidistant" and (raw.width, raw.height) in ((512, 512), (1024, 1024))
    return False


_DERIVED: dict[tuple, PinholeGrid] = {}


def model_grid_for(sequence: Sequence) -> PinholeGrid:
    """The pinned profile of sequence.dataset when its cam0 is that dataset's rig, else a
    grid derived from its camera with the recipe (derived once per camera, so its remap maps
    are cached too, and printed as a warning: it is not one of the authors' profiles)."""
    raw = sequence.calib.camera
    if sequence.dataset in MODEL_GRID_PROFILES and is_dataset_rig(raw, sequence.dataset):
        return MODEL_GRID_PROFILES[sequence.dataset]
    if raw.key() not in _DERIVED:
        grid = derive_model_grid(raw, name=f"derived:{raw.model}-{raw.width}x{raw.height}")
        _log.warning("%s (camera %s)", grid.describe(), raw.describe())
        _DERIVED[raw.key()] = grid
    return _DERIVED[raw.key()]


def _round_to_multiple(x: float, m: int) -> int:
    return max(m, int(math.floor(x / m + 0.5)) * m)


def derive_model_grid(raw: CameraModel, name: str = "derived") -> PinholeGrid:
    """The model grid for any raw camera, by the authors' recipe (DESIGN.md §5).

    1. undistorted pinhole K: OpenCV optimal new camera matrix with alpha 0 (pinhole) or the
       fisheye new camera matrix with balance 0 (equidistant), same image size;
    2. principal point to the image centre, focal lengths x 1.05, square pixels (rows
       resampled by fx / fy);
    3. fisheye: centre crop to 4:3;
    4. resize to width 518, height rounded to a multiple of 14 (cropped, pixels stay square).
    """
    W, H = raw.width, raw.height
    if raw.model == "pinhole-radtan":
        K_new, _ = cv2.getOptimalNewCameraMatrix(raw.K, raw.distortion, (W, H), 0.0, (W, H))
    elif raw.model == "equidistant":
        K_new = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            raw.K, raw.distortion.reshape(4, 1), (W, H), np.eye(3), balance=0.0
        )
    else:
        K_new = raw.K
    fx, fy = K_new[0, 0] * FOCAL_ZOOM, K_new[1, 1] * FOCAL_ZOOM
    # Square pixels: the image is stretched vertically by fx / fy (focal fx on both axes).
    w_c, h_c = float(W), H * fx / fy
    if raw.model == "equidistant":
        if w_c / h_c < 4.0 / 3.0:
            h_c = w_c * 3.0 / 4.0
        else:
            w_c = h_c * 4.0 / 3.0
    s = GRID_WIDTH / w_c
    height = _round_to_multiple(h_c * s, GRID_MULTIPLE)
    # Rounding the height to a multiple of 14 stretches the rows slightly (as the pinned
    # EuRoC profile, whose fx != fy, shows).
    return PinholeGrid(
        name,
        GRID_WIDTH,
        height,
        float(fx * s),
        float(fx * s * height / (h_c * s)),
        GRID_WIDTH / 2.0,
        height / 2.0,
    )
