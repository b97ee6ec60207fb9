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
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.models.base import Prediction
from ffinit_core.models.profiles import EmulatorProfile, resolve_profile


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
        self._frames: OrderedDict[tuple, tuple] = OrderedDict()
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
        invd, edge, sky = zip(*(self._true_frame(int(t), camera) for t in t_ns), strict=True)
        invd, edge, sky = np.stack(invd), np.stack(edge), np.stack(sky)
        inside = self._inside(camera)
        depth = np.where(invd > 0, 1.0 / np.maximum(invd, 1e-12), 0.0).astype(np.float32)
        scene = (depth > 0) & inside[None]
        mean_depth = float(depth[scene].mean()) if np.any(scene) else 1.0
        max_depth = float(depth[scene].max()) if np.any(scene) else 1.0

        texture = self._texture(images, camera) if images is not None else np.ones((N, H, W))
        # --- depth errors (relative, along each pixel's ray) ---
        if prof.depth_smooth > 0:
            depth = depth * (1.0 + self._smooth_field(rng, N, H, W))
        if prof.depth_noise > 0:
            sigma = prof.depth_noise * (2.0 - texture)  # textureless cells: twice the noise
            depth = depth * (1.0 + sigma * rng.standard_normal((N, H, W), dtype=np.float32))
        # sky: finite, wrong depth (the model always answers something)
        sky_depth = prof.sky_depth_factor * max_depth
        sky_d = sky_depth * (1.0 + 0.3 * rng.random((N, H, W), dtype=np.float32))
        depth = np.where(sky & inside[None], sky_d, depth)

        # --- back-projection with the grid K (or a wrong focal when the model guesses it) ---
        rays = self._rays(camera).reshape(-1, 3)  # [H*W,3], z = 1
        if not prof.intrinsics and prof.focal_err > 0:
            f_scale = 1.0 / (1.0 + prof.focal_err * rng.standard_normal())
            rays = rays * np.array([f_scale, f_scale, 1.0], dtype=np.float32)

        # --- into C0 with the true poses, then per-frame pose error ---
        R_C0_Ci, p_C0_Ci = self._relative_poses(t_ns)
        if prof.pose_rot_deg > 0 or prof.pose_trans_rel > 0:
            dR = Rotation.from_rotvec(
                np.radians(prof.pose_rot_deg) * rng.standard_normal((N, 3))
            ).as_matrix()
            dp = prof.pose_trans_rel * mean_depth * rng.standard_normal((N, 3))
            dR[0], dp[0] = np.eye(3), 0.0  # C0 is the map's own frame
            R_C0_Ci = dR @ R_C0_Ci
            p_C0_Ci = p_C0_Ci + dp

        # --- confidence: >= 1 on valid cells, 0 = invalid ---
        tex = prof.conf_floor + (1.0 - prof.conf_floor) * texture
        conf = 1.0 + prof.conf_gain * tex
        conf = np.where(edge, 1.0 + (conf - 1.0) * prof.flying_conf, conf)
        conf = np.where(sky, 1.0 + prof.sky_conf * rng.random((N, H, W), dtype=np.float32), conf)
        valid = inside[None] & ((depth > 0) | sky)
        if prof.mask_edges:
            valid &= ~edge & ~sky
        conf = np.where(valid, conf, 0.0).astype(np.float32)

        # P_C0 = R_C0_Ci (d ray) + p_C0_Ci per frame (cv2.transform: SIMD, no temporaries)
        rays3 = rays.reshape(H, W, 3)
        pts = np.empty((N, H, W, 3), np.float32)
        dist_sum, n_valid = 0.0, 0
        for i in range(N):
            Rt = np.hstack([R_C0_Ci[i], p_C0_Ci[i][:, None]]).astype(np.float32)
            pts[i] = cv2.transform(rays3 * depth[i][..., None], Rt)
            pts[i] *= valid[i][..., None]
            dist = cv2.magnitude(
                cv2.magnitude(pts[i][..., 0], pts[i][..., 1]), pts[i][..., 2]
            )  # |P| per cell
            dist_sum += float(dist[valid[i]].sum())
            n_valid += int(np.count_nonzero(valid[i]))

        # --- arbitrary similarity (scale) then normalisation by the mean distance ---
        arbitrary = float(np.exp(prof.scale_log_std * rng.standard_normal()))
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

    def _true_frame(self, t_ns: int, camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(inverse depth, depth-edge mask, sky mask) on the grid, cached per frame."""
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
        map_x, map_y = camera.remap_maps(raw)
        hole = depth <= 0
        invd = np.where(hole, 0.0, 1.0 / np.where(hole, 1.0, depth)).astype(np.float32)
        # a raw pixel is on an edge when its 3x3 neighbourhood spans a relative step
        hi = cv2.dilate(invd, np.ones((3, 3), np.uint8))
        lo = cv2.erode(invd, np.ones((3, 3), np.uint8))
        raw_edge = ((hi - lo) > self.profile.edge_rel * hi) & ~hole
        lin = cv2.INTER_LINEAR
        invd_g = cv2.remap(invd, map_x, map_y, lin, borderMode=cv2.BORDER_CONSTANT)
        edge_g = cv2.remap(raw_edge.astype(np.float32), map_x, map_y, lin) > 0
        hole_f = hole.astype(np.float32)
        hole_g = cv2.remap(hole_f, map_x, map_y, lin, borderMode=cv2.BORDER_REPLICATE)
        sky = hole_g > 0.5
        edge_g |= (hole_g > 0) & ~sky  # cells that mix scene and sky
        invd_g = np.where(sky, 0.0, invd_g)
        out = (invd_g, edge_g, sky)
        self._frames[key] = out
        if len(self._frames) > self._cache_frames:
            self._frames.popitem(last=False)
        return out

    def _inside(self, camera) -> np.ndarray:
        return np.asarray(camera.valid_mask(self.sequence.calib.camera))

    @staticmethod
    def _rays(camera) -> np.ndarray:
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
            f = img.astype(np.float32)
            gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3)
            gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3)
            mag = cv2.blur(np.sqrt(gx * gx + gy * gy), (5, 5))
            out[i] = np.clip(mag / self.profile.grad_ref, 0.0, 1.0)
        return out

    def _smooth_field(self, rng: np.random.Generator, N: int, H: int, W: int) -> np.ndarray:
        """Low-frequency relative depth error [N,H,W]: coarse random grid, cubic upsampling."""
        c = max(2, self.profile.smooth_cells)
        a = self.profile.depth_smooth_shared
        shared = rng.standard_normal((c, c)).astype(np.float32)
        out = np.empty((N, H, W), np.float32)
        for i in range(N):
            own = rng.standard_normal((c, c)).astype(np.float32)
            coarse = np.sqrt(a) * shared + np.sqrt(1.0 - a) * own
            out[i] = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
        return self.profile.depth_smooth * out
