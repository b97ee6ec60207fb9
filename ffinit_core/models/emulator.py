"""An emulated feed-forward point-map model built from true depth and poses (DESIGN §8).

For each keyframe: the true depth (depth0/) is resampled onto the model grid (inverse depth,
bilinear), back-projected with the grid's K, moved into C0 with the true poses
(ground truth + T_I_C), then the profile's errors are applied: per-frame pose error, smooth
and fine relative depth error, focal error (models without intrinsics), flying pixels at
depth edges, finite wrong depth with low confidence on sky, lower confidence on textureless
cells. Finally the map is normalised by its mean distance, as VGGT does; the factor is
``meta["true_scale"]`` (metric = true_scale * predicted).

Deterministic: the random errors of a window come from a generator seeded with the seed, the
profile and the keyframe timestamps, so the same inputs give the same prediction.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.models.base import Prediction
from ffinit_core.models.profiles import EmulatorProfile, resolve_profile


@dataclass
class _TrueFrame:
    """Error-free depth of one frame on the model grid (cached: it never changes)."""

    depth: np.ndarray  # [H,W] float32, 0 where no scene (sky, outside, invalid)
    edge: np.ndarray  # [H,W] bool: bilinear neighbourhood straddles a depth edge
    sky: np.ndarray  # [H,W] bool: no depth (infinite)
    valid: np.ndarray  # [H,W] bool: inside the raw image, scene or sky
    n_scene: int
    depth_sum: float
    depth_max: float
    valid_exact: np.ndarray  # valid without edges and sky (the perfect profile)
    n_edge: int
    n_sky: int


class Emulator:
    """PointMapModel from a sequence's true depth and poses with a profile's errors."""

    def __init__(
        self,
        sequence,
        profile: str | EmulatorProfile = "vggt",
        seed: int = 0,
        overrides: dict[str, Any] | None = None,
        cache_frames: int = 64,
    ):
        self.sequence = sequence
        self.profile = resolve_profile(profile, overrides)
        self.seed = int(seed)
        self.name = f"emulator:{self.profile.name}"
        if sequence.gt is None:
            raise DataError(sequence.root, None, "ground truth poses for the emulator")
        if sequence.frames.depth_paths is None:
            raise DataError(sequence.root, None, "depth0/ images (synthetic) for the emulator")
        self._frames: OrderedDict[tuple, _TrueFrame] = OrderedDict()
        self._static: dict[tuple, np.ndarray] = {}
        self._cache_frames = cache_frames

    # --- PointMapModel -------------------------------------------------------------
    def key(self) -> str:
        digest = hashlib.sha1(repr(sorted(self.profile.to_dict().items())).encode()).hexdigest()
        return f"{self.name}:seed{self.seed}:{digest[:10]}"

    def predict(self, images: np.ndarray, camera, t_ns: np.ndarray) -> Prediction:
        """Point maps [N,H,W,3] in C0 and confidences [N,H,W] for the keyframes at t_ns."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        prof = self.profile
        rng = np.random.default_rng(self._seed_sequence(t_ns))
        H, W = camera.height, camera.width
        N = t_ns.shape[0]
        truth = [self._true_frame(int(t), camera) for t in t_ns]
        n_scene = sum(f.n_scene for f in truth)
        mean_depth = sum(f.depth_sum for f in truth) / n_scene if n_scene else 1.0
        max_depth = max((f.depth_max for f in truth), default=1.0) or 1.0
        texture = self._texture(images, camera) if images is not None else None

        # window-wide draws first (fixed order keeps a profile's errors reproducible)
        rays = self._rays(camera)  # [H,W,3], z = 1
        if not prof.intrinsics and prof.focal_err > 0:
            f_scale = 1.0 / (1.0 + prof.focal_err * rng.standard_normal())
            rays = rays * np.array([f_scale, f_scale, 1.0], dtype=np.float32)
        R_C0_Ci, p_C0_Ci = self._relative_poses(t_ns)
        if prof.pose_rot_deg > 0 or prof.pose_trans_rel > 0:
            dR = Rotation.from_rotvec(
                np.radians(prof.pose_rot_deg) * rng.standard_normal((N, 3))
            ).as_matrix()
            dp = prof.pose_trans_rel * mean_depth * rng.standard_normal((N, 3))
            dR[0], dp[0] = np.eye(3), 0.0  # C0 is the map's own frame
            R_C0_Ci = dR @ R_C0_Ci
            p_C0_Ci = p_C0_Ci + dp
        fields = self._smooth_fields(rng, N, H, W) if prof.depth_smooth > 0 else None
        arbitrary = float(np.exp(prof.scale_log_std * rng.standard_normal()))

        pts = np.empty((N, H, W, 3), np.float32)
        conf = np.empty((N, H, W), np.float32)
        dist_sum, n_valid = 0.0, 0
        for i, f in enumerate(truth):
            tex = texture[i] if texture is not None else np.ones((H, W), np.float32)
            d = f.depth.copy()
            if fields is not None:  # smooth relative error along each pixel's ray
                d *= fields[i]
            if prof.depth_noise > 0:  # fine noise, twice as strong on textureless cells
                noise = rng.standard_normal((H, W), dtype=np.float32)
                noise *= np.float32(prof.depth_noise) * (2.0 - tex)
                noise += 1.0
                d *= noise
            c = np.float32(prof.conf_gain * (1.0 - prof.conf_floor)) * tex
            c += np.float32(1.0 + prof.conf_gain * prof.conf_floor)
            if prof.mask_edges:
                valid = f.valid_exact
            else:
                valid = f.valid
                if f.n_edge:  # flying pixels: kept, with a lower confidence
                    c[f.edge] = 1.0 + (c[f.edge] - 1.0) * prof.flying_conf
                if f.n_sky:  # the model answers something finite, with low confidence
                    sky_d = prof.sky_depth_factor * max_depth
                    d[f.sky] = sky_d * (1.0 + 0.3 * rng.random(f.n_sky, dtype=np.float32))
                    c[f.sky] = 1.0 + prof.sky_conf * rng.random(f.n_sky, dtype=np.float32)
            np.copyto(d, 0.0, where=~valid)
            np.copyto(c, 0.0, where=~valid)
            conf[i] = c
            # P_C0 = d (R_C0_Ci ray) + p_C0_Ci on valid cells, one plane per axis. Plain
            # numpy elementwise float32: bit-identical on every run (cv2's SIMD paths may
            # round the last bit differently with the buffer's alignment)
            R = R_C0_Ci[i].astype(np.float32)
            p = p_C0_Ci[i].astype(np.float32)
            vf = valid.astype(np.float32)
            sq = np.zeros((H, W), np.float32)
            for k in range(3):
                plane = rays[..., 0] * R[k, 0]
                plane += rays[..., 1] * R[k, 1]
                plane += R[k, 2]
                plane *= d
                plane += p[k] * vf
                pts[i, ..., k] = plane
                sq += plane * plane
            dist_sum += float(np.sum(np.sqrt(sq), dtype=np.float64))  # invalid cells are 0
            n_valid += int(np.count_nonzero(valid))

        # arbitrary similarity (scale), then normalisation by the mean distance (as VGGT)
        mean_dist = (dist_sum / n_valid if n_valid else 1.0) * arbitrary
        pts *= np.float32(arbitrary / mean_dist)
        true_scale = mean_dist / arbitrary
        meta = {
            "true_scale": true_scale,
            "profile": prof.name,
            "seed": self.seed,
            "t_ns": [int(t) for t in t_ns],
        }
        return Prediction(pts, conf, self.name, meta)

    # --- helpers -------------------------------------------------------------------------
    def _seed_sequence(self, t_ns: np.ndarray) -> np.random.SeedSequence:
        prof_hash = int(hashlib.sha1(self.profile.name.encode()).hexdigest()[:8], 16)
        return np.random.SeedSequence([self.seed, prof_hash, *[int(t) for t in t_ns]])

    def _frame_index(self, t_ns: int) -> int:
        frames = self.sequence.frames
        i = frames.nearest(t_ns)
        if abs(int(frames.t_ns[i]) - t_ns) > 1_000_000:  # 1 ms: not a camera frame
            raise DataError(self.sequence.root, None, f"a camera frame at t = {t_ns} ns")
        return i

    def _true_frame(self, t_ns: int, camera) -> _TrueFrame:
        """True depth on the grid with its edge / sky masks, cached per frame."""
        i = self._frame_index(t_ns)
        key = (i, camera.name, camera.width, camera.height, self.profile.edge_rel)
        if key in self._frames:
            self._frames.move_to_end(key)
            return self._frames[key]
        raw = self.sequence.calib.camera
        depth = self.sequence.frames.load_depth(i)
        if depth.shape != (raw.height, raw.width):
            raise DataError(
                self.sequence.frames.depth_paths[i], None, f"{raw.width}x{raw.height} depth"
            )
        hole = depth <= 0
        invd = np.where(hole, 0.0, 1.0 / np.where(hole, 1.0, depth)).astype(np.float32)
        # a raw pixel is on an edge when its 3x3 neighbourhood spans a relative step
        hi = cv2.dilate(invd, np.ones((3, 3), np.uint8))
        lo = cv2.erode(invd, np.ones((3, 3), np.uint8))
        raw_edge = ((hi - lo) > self.profile.edge_rel * hi) & ~hole
        # bilinear in inverse depth: exact for planes in a pinhole image, and across a depth
        # edge it gives the in-between values that real models show as flying pixels
        bil = self._bilinear(camera)
        invd_g = bil(invd)
        edge_g = bil(raw_edge.astype(np.float32)) > 0
        hole_g = bil(hole.astype(np.float32))
        sky = hole_g > 0.5
        edge_g |= (hole_g > 0) & ~sky  # cells that mix scene and sky
        inside = self._inside(camera)
        scene = (invd_g > 0) & ~sky & inside
        d = np.zeros_like(invd_g)
        d[scene] = 1.0 / invd_g[scene]
        edge_g &= inside
        sky &= inside
        out = _TrueFrame(
            depth=d,
            edge=edge_g,
            sky=sky,
            valid=(scene | sky) & inside,
            n_scene=int(np.count_nonzero(scene)),
            depth_sum=float(np.sum(d, dtype=np.float64)),
            depth_max=float(d.max()) if d.size else 0.0,
            valid_exact=scene & ~edge_g,
            n_edge=int(np.count_nonzero(edge_g)),
            n_sky=int(np.count_nonzero(sky)),
        )
        self._frames[key] = out
        if len(self._frames) > self._cache_frames:
            self._frames.popitem(last=False)
        return out

    def _bilinear(self, camera):
        """Bilinear sampler raw image -> grid (numpy, bit-reproducible), cached per camera."""
        key = ("bilinear", camera.name, camera.width, camera.height)
        if key not in self._static:
            raw = self.sequence.calib.camera
            map_x, map_y = camera.remap_maps(raw)
            x = np.clip(map_x, 0, raw.width - 1.0)
            y = np.clip(map_y, 0, raw.height - 1.0)
            x0 = np.minimum(np.floor(x).astype(np.int64), raw.width - 2)
            y0 = np.minimum(np.floor(y).astype(np.int64), raw.height - 2)
            wx = (x - x0).astype(np.float32)
            wy = (y - y0).astype(np.float32)
            idx = y0 * raw.width + x0
            w = [(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy]
            offs = [0, 1, raw.width, raw.width + 1]

            def sample(img: np.ndarray) -> np.ndarray:
                flat = img.reshape(-1)
                out = w[0] * flat[idx]
                for wk, o in zip(w[1:], offs[1:], strict=True):
                    out += wk * flat[idx + o]
                return out

            self._static[key] = sample
        return self._static[key]

    def _inside(self, camera) -> np.ndarray:
        key = ("inside", camera.name, camera.width, camera.height)
        if key not in self._static:
            self._static[key] = np.asarray(camera.valid_mask(self.sequence.calib.camera))
        return self._static[key]

    def _rays(self, camera) -> np.ndarray:
        key = ("rays", camera.name, camera.width, camera.height, camera.fx, camera.cx)
        if key not in self._static:
            self._static[key] = self._make_rays(camera)
        return self._static[key]

    @staticmethod
    def _make_rays(camera) -> np.ndarray:
        u = (np.arange(camera.width, dtype=np.float32) - camera.cx) / camera.fx
        v = (np.arange(camera.height, dtype=np.float32) - camera.cy) / camera.fy
        rays = np.empty((camera.height, camera.width, 3), np.float32)
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def _relative_poses(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R_C0_Ci [N,3,3], p_C0_Ci [N,3] from the ground truth and T_I_C."""
        gt = self.sequence.gt
        R_G_I = gt.rotation(t_ns).as_matrix()
        p_G_I = gt.position(t_ns)
        R_I_C = self.sequence.calib.R_I_C
        p_I_C = self.sequence.calib.p_I_C
        R_G_C = R_G_I @ R_I_C
        p_G_C = p_G_I + R_G_I @ p_I_C
        R_C0_G = R_G_C[0].T
        return R_C0_G[None] @ R_G_C, (p_G_C - p_G_C[0]) @ R_C0_G.T

    def _texture(self, images: np.ndarray, camera) -> np.ndarray:
        """Texture in [0, 1] per cell: smoothed image gradient magnitude / grad_ref."""
        out = np.empty((images.shape[0], camera.height, camera.width), np.float32)
        for i, img in enumerate(images):
            # integer Sobel and box filter: exact, so confidences are bit-reproducible
            gx = cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3).astype(np.float32)
            gy = cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3).astype(np.float32)
            mag = np.sqrt(gx * gx + gy * gy).astype(np.uint16)
            mag = cv2.blur(mag, (5, 5)).astype(np.float32)
            out[i] = np.minimum(mag * np.float32(1.0 / self.profile.grad_ref), 1.0)
        return out

    def _smooth_fields(self, rng: np.random.Generator, N: int, H: int, W: int) -> np.ndarray:
        """1 + low-frequency relative depth error [N,H,W]: coarse random grid, cubic upsampled;
        a fraction depth_smooth_shared of it is common to all frames of the window."""
        c = max(2, self.profile.smooth_cells)
        a = self.profile.depth_smooth_shared
        shared = rng.standard_normal((c, c)).astype(np.float32)
        out = np.empty((N, H, W), np.float32)
        for i in range(N):
            own = rng.standard_normal((c, c)).astype(np.float32)
            coarse = self.profile.depth_smooth * (np.sqrt(a) * shared + np.sqrt(1.0 - a) * own)
            out[i] = cv2.resize(coarse + 1.0, (W, H), interpolation=cv2.INTER_CUBIC)
        return out
