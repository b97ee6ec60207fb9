"""An emulated feed-forward point-map model built from true depth and poses (DESIGN §8).

For each keyframe: the true depth (depth0/) is resampled onto the model grid (inverse depth,
bilinear), back-projected with the grid's K, moved into C0 with the true poses
(ground truth + T_I_C), then the profile's errors are applied: pose errors (per frame, and the
window's smooth drift: models/pose_errors.py), smooth and fine relative depth error, focal
error (models without intrinsics), flying pixels at depth edges, finite wrong depth on sky
(low confidence, except a profile-set fraction of it: the open-sky failure), lower
confidence on textureless cells. The errors follow the image (docs/emulator.md): a frame's
motion during its exposure (image_formation.csv of the simulator) raises its pose and depth
errors, and the texture measured on the (blurred, noisy) image sets the confidence. The map
is normalised by its mean distance, as VGGT does (metric = meta["true_scale"] * predicted).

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
from ffinit_core.models.bilinear import Bilinear as _Bilinear
from ffinit_core.models.pose_errors import perturb_poses
from ffinit_core.models.profiles import SCALE_SEP, EmulatorProfile, resolve_profile
from ffinit_core.world import REGISTRY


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
            raise DataError(
                sequence.root,
                None,
                "depth0/ images (synthetic) for the emulator; this sequence has none, so "
                "it needs a real model's predictions: compute them on a GPU machine with "
                f"`ffinit-predict --seq {sequence.root} --model vggt --out <cache>` "
                "(docs/real_models.md), then add `--model vggt --cache <cache>`",
            )
        self._frames: OrderedDict[tuple, _TrueFrame] = OrderedDict()
        self._static: dict[tuple, np.ndarray] = {}
        self._cache_frames = cache_frames
        from ffinit_core.io.image_formation import read_records
        from ffinit_core.io.world_calibration import read_world_calibration

        #: per-frame exposure and blur of a sequence rendered with image formation, or None
        self._formation = read_records(sequence.root / "mav0")
        # the world's camera (T_I_C, time offset) a model sees; calib is the nominal one
        world = read_world_calibration(sequence.root / "mav0")
        truth = world if world is not None else sequence.calib
        self._R_I_C, self._p_I_C = truth.R_I_C, truth.p_I_C
        self._offset_ns = 0 if world is None else int(round(world.time_offset_s * 1e9))
        if self._formation is not None and not np.array_equal(
            self._formation["t_ns"], sequence.frames.t_ns
        ):
            raise DataError(
                sequence.root / "mav0" / "cam0" / "image_formation.csv",
                None,
                "one row per cam0 frame, at the cam0 timestamps",
            )

    # --- PointMapModel -------------------------------------------------------------
    def key(self) -> str:
        digest = hashlib.sha1(repr(sorted(self.profile.to_dict().items())).encode()).hexdigest()
        return f"{self.name}:seed{self.seed}:{digest[:10]}"

    def cache_variant(self) -> str:
        """The prediction cache's variant for this emulator: seed, profile and sequence.

        An emulated prediction is a function of the sequence's truth (its depth and poses),
        not only of the images and keyframe times the cache keys on: two synthetic sequences
        with the same timestamps (they often start at t = 0) and similar first images must
        not share entries, and neither may two calibrations of one profile. The truth digest
        hashes the ground-truth trajectory, so a copy of a sequence elsewhere keeps its
        entries.
        """
        gt = self.sequence.gt
        h = hashlib.sha1(np.ascontiguousarray(gt.t_ns, dtype=np.int64).tobytes())
        h.update(np.round(np.asarray(gt.p_G_I, dtype=np.float64), 9).tobytes())
        h.update(np.round(np.asarray(gt.q_G_I, dtype=np.float64), 12).tobytes())
        return f"{self.key().removeprefix(self.name + ':')}:gt{h.hexdigest()[:10]}"

    def predict(self, images: np.ndarray, camera, t_ns: np.ndarray) -> Prediction:
        """Point maps [N,H,W,3] in C0 and confidences [N,H,W] for the keyframes at t_ns.

        The random draws are made on the calling thread in a fixed order; the per-frame
        work (true depth of frames not cached, texture, the maps) runs on worker threads
        (numpy and OpenCV release the GIL). Each element is computed by the same float32
        operations whichever thread does it, so the prediction is bit-identical.
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        prof = self.profile
        rng = np.random.default_rng(self._seed_sequence(t_ns))
        H, W = camera.height, camera.width
        N = t_ns.shape[0]
        truth = self._true_frames(t_ns, camera)
        n_scene = sum(f.n_scene for f in truth)
        mean_depth = sum(f.depth_sum for f in truth) / n_scene if n_scene else 1.0
        max_depth = max((f.depth_max for f in truth), default=1.0) or 1.0

        # window-wide draws first (fixed order keeps a profile's errors reproducible)
        rays = self._rays(camera)  # [H,W,3], z = 1
        ray_u, ray_v = rays[0, :, 0], rays[:, 0, 1]  # a ray's x depends on its column only
        if not prof.intrinsics and prof.focal_err > 0:
            f_scale = np.float32(1.0 / (1.0 + prof.focal_err * rng.standard_normal()))
            ray_u, ray_v = ray_u * f_scale, ray_v * f_scale
        R_C0_Ci, p_C0_Ci = self._relative_poses(t_ns)
        sigmas = self._pose_sigmas(t_ns, mean_depth)
        R_C0_Ci, p_C0_Ci = perturb_poses(
            prof, rng, t_ns, R_C0_Ci, p_C0_Ci, sigmas, mean_depth, self._rotations
        )
        coarse = self._smooth_coarse(rng, N) if prof.depth_smooth > 0 else None
        depth_gain = self._blur_depth_gain(t_ns)
        if coarse is not None and depth_gain is not None:
            coarse = [c * np.float32(g) for c, g in zip(coarse, depth_gain, strict=True)]
        arbitrary = float(np.exp(prof.scale_log_std * rng.standard_normal()))

        pts = np.empty((N, H, W, 3), np.float32)
        conf = np.empty((N, H, W), np.float32)
        # Per-frame draws in frame order on this thread; each frame's work starts on a
        # worker as soon as its draws are made.
        pool = _worker_pool() if N > 1 else None
        pending = []
        for i, f in enumerate(truth):
            noise = sky_r = sky_c = sky_field = None
            if prof.depth_noise > 0:
                noise = rng.standard_normal((H, W), dtype=np.float32)
            if not prof.mask_edges and f.n_sky:
                sky_r = rng.random(f.n_sky, dtype=np.float32)
                sky_c = rng.random(f.n_sky, dtype=np.float32)
                if prof.sky_pass_rate > 0:
                    cells = max(2, prof.smooth_cells)
                    sky_field = rng.standard_normal((cells, cells)).astype(np.float32)
            img = images[i] if images is not None else None
            c = coarse[i] if coarse is not None else None
            noise_gain = 1.0 if depth_gain is None else float(depth_gain[i])
            sky = (sky_r, sky_c, sky_field)
            tex_in = None if img is None else (img, self._noise_model(camera, t_ns[i]))
            args = (f, tex_in, c, noise, noise_gain, sky, R_C0_Ci[i], p_C0_Ci[i], max_depth)
            call = (self._frame, args, ray_u, ray_v, pts[i], conf[i])
            pending.append(pool.submit(*call) if pool is not None else call[0](*call[1:]))
        dist_sum, n_valid = 0.0, 0
        for job in pending:  # in frame order: the same float sum
            frame_sum, frame_valid = job.result() if pool is not None else job
            dist_sum += frame_sum
            n_valid += frame_valid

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
        meta.update(self._camera_head(t_ns, R_C0_Ci, p_C0_Ci, mean_depth, true_scale))
        return Prediction(pts, conf, self.name, meta)

    # --- camera head (issue 13: LC's poses, the baselines' per-frame depth) ------------------
    def _camera_head(self, t_ns, R_C0_Ci, p_C0_Ci, mean_depth: float, true_scale: float) -> dict:
        """meta R_C0_Ci [N,3,3], p_C0_Ci [N,3] (predicted scale): the poses the maps were built
        with, plus the profile's camera-head error (head_rot_deg, head_trans_rel) on frames
        1..N-1. Drawn from a stream of its own, so the point maps do not change with it."""
        prof = self.profile
        R = np.array(R_C0_Ci, dtype=np.float64)
        p = np.array(p_C0_Ci, dtype=np.float64)
        if prof.head_rot_deg > 0 or prof.head_trans_rel > 0:
            rng = np.random.default_rng(self._seed_sequence(t_ns).spawn(1)[0])
            n = R.shape[0]
            dR = Rotation.from_rotvec(
                np.radians(prof.head_rot_deg) * rng.standard_normal((n, 3))
            ).as_matrix()
            dp = prof.head_trans_rel * mean_depth * rng.standard_normal((n, 3))
            dR[0], dp[0] = np.eye(3), 0.0  # C0 stays the reference
            R, p = dR @ R, p + dp
        # nested lists, like the other meta entries (meta compares with ==, caches as JSON)
        return {"R_C0_Ci": R.tolist(), "p_C0_Ci": (p / true_scale).tolist()}

    def _frame(self, args, ray_u, ray_v, pts_i, conf_i) -> tuple[float, int]:
        """One frame's map into pts_i [H,W,3] and conf_i [H,W] (any thread; no draws here).
        Returns the sum of its cells' distances and its number of valid cells."""
        f, tex_in, coarse, noise, noise_gain, sky, R_C0_Ci, p_C0_Ci, max_depth = args
        sky_r, sky_c, sky_field = sky
        prof = self.profile
        H, W = conf_i.shape
        tex = self._texture1(*tex_in) if tex_in is not None else np.ones((H, W), np.float32)
        d = f.depth.copy()
        if coarse is not None:  # smooth relative error along each pixel's ray
            field = cv2.resize(coarse + 1.0, (W, H), interpolation=cv2.INTER_CUBIC)
            d *= field.astype(np.float32, copy=False)
        if noise is not None:  # fine noise, twice as strong on textureless cells
            noise *= np.float32(prof.depth_noise * noise_gain) * (2.0 - tex)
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
                d[f.sky] = sky_d * (1.0 + 0.3 * sky_r)
                c[f.sky] = self._sky_confidence(f, sky_c, sky_field, W, H)
        np.copyto(d, 0.0, where=~valid)
        np.copyto(c, 0.0, where=~valid)
        conf_i[...] = c
        # P_C0 = d (R_C0_Ci ray) + p_C0_Ci on valid cells, one plane per axis. Plain
        # numpy elementwise float32: bit-identical on every run (cv2's SIMD paths may
        # round the last bit differently with the buffer's alignment)
        R = R_C0_Ci.astype(np.float32)
        p = p_C0_Ci.astype(np.float32)
        vf = valid.astype(np.float32)
        sq = np.zeros((H, W), np.float32)
        for k in range(3):
            # ray x R[k,0] + ray y R[k,1] per column / row, summed on the grid
            plane = np.add((ray_u * R[k, 0])[None, :], (ray_v * R[k, 1])[:, None])
            plane += R[k, 2]
            plane *= d
            plane += p[k] * vf
            pts_i[..., k] = plane
            sq += plane * plane
        # invalid cells are 0
        return float(np.sum(np.sqrt(sq), dtype=np.float64)), int(np.count_nonzero(valid))

    def _sky_confidence(self, f, sky_c, sky_field, W: int, H: int) -> np.ndarray:
        """Confidences of the sky cells: 1 + U(0, sky_conf), below any threshold, except the
        sky_pass_rate fraction of them where a smooth random field is highest (blobs): those
        get 1 + conf_gain (1 + U) / 2, as confident as textured scene."""
        prof = self.profile
        low = 1.0 + prof.sky_conf * sky_c
        if sky_field is None:
            return low
        values = cv2.resize(sky_field, (W, H), interpolation=cv2.INTER_CUBIC)[f.sky]
        n_pass = int(round(prof.sky_pass_rate * f.n_sky))
        passing = np.zeros(f.n_sky, bool)
        passing[np.argsort(values, kind="stable")[f.n_sky - n_pass :]] = True
        high = 1.0 + np.float32(prof.conf_gain / 2) * (1.0 + sky_c)
        return np.where(passing, high, low)

    def _formation_rows(self, t_ns: np.ndarray) -> np.ndarray | None:
        """Rows of image_formation.csv of the frames at t_ns, or None without one."""
        if self._formation is None:
            return None
        return np.array([self._frame_index(int(t)) for t in t_ns])

    def _pose_sigmas(self, t_ns: np.ndarray, mean_depth: float):
        """Per-frame pose error std ([N,1] rad, [N,1] m), or None for no pose error:
        pose_rot_deg and pose_trans_rel * mean depth, each in quadrature with
        blur_pose_gain * (the camera's rotation / translation during the exposure) / sqrt(12)
        on sequences with image formation (frames rendered blurred)."""
        prof = self.profile
        N = t_ns.shape[0]
        rot = np.full((N, 1), np.radians(prof.pose_rot_deg))
        trans = np.full((N, 1), prof.pose_trans_rel * mean_depth)
        rows = self._formation_rows(t_ns) if prof.blur_pose_gain > 0 else None
        if rows is not None:  # frames rendered without blur count as instantaneous
            blurred = self._formation["blur_p95_px"][rows] > 0
            half = np.rint(self._formation["exposure_s"][rows] * 0.5e9 * blurred).astype(np.int64)
            if np.any(half > 0):
                rot_e, trans_e = self._exposure_motion(t_ns, half)
                k = prof.blur_pose_gain / np.sqrt(12.0)
                return np.hypot(rot, k * rot_e[:, None]), np.hypot(trans, k * trans_e[:, None])
        if prof.pose_rot_deg > 0 or prof.pose_trans_rel > 0:
            return rot, trans
        return None

    def _exposure_motion(self, t_ns: np.ndarray, half_ns: np.ndarray):
        """Rotation [rad] and translation [m] of the camera from t - T/2 to t + T/2 per
        frame, from the ground truth."""
        gt = self.sequence.gt
        R_I_C, p_I_C = self._R_I_C, self._p_I_C
        ends = []
        for t in (t_ns + self._offset_ns - half_ns, t_ns + self._offset_ns + half_ns):
            R_G_I = gt.rotation(t)
            ends.append((R_G_I * Rotation.from_matrix(R_I_C), gt.position(t) + R_G_I.apply(p_I_C)))
        (Ra, pa), (Rb, pb) = ends
        return (Ra.inv() * Rb).magnitude(), np.linalg.norm(pb - pa, axis=1)

    def _blur_depth_gain(self, t_ns: np.ndarray) -> np.ndarray | None:
        """1 + blur_px / blur_depth_px per frame (the depth errors' factor), or None."""
        prof = self.profile
        rows = self._formation_rows(t_ns) if prof.blur_depth_px > 0 else None
        if rows is None:
            return None
        return 1.0 + self._formation["blur_px"][rows] / prof.blur_depth_px

    # --- helpers -------------------------------------------------------------------------
    def _seed_sequence(self, t_ns: np.ndarray) -> np.random.SeedSequence:
        # a scaled profile (vggt@2) draws its profile's errors, times the scale: a sweep of
        # the model's quality moves the same errors, not new ones
        base = self.profile.name.split(SCALE_SEP, 1)[0]
        prof_hash = int(hashlib.sha1(base.encode()).hexdigest()[:8], 16)
        return np.random.SeedSequence([self.seed, prof_hash, *[int(t) for t in t_ns]])

    def _frame_index(self, t_ns: int) -> int:
        frames = self.sequence.frames
        i = frames.nearest(t_ns)
        if abs(int(frames.t_ns[i]) - t_ns) > 1_000_000:  # 1 ms: not a camera frame
            raise DataError(self.sequence.root, None, f"a camera frame at t = {t_ns} ns")
        return i

    def _true_frames(self, t_ns: np.ndarray, camera) -> list[_TrueFrame]:
        """True depth on the grid of the frames at t_ns, cached per frame; the frames not
        cached are read and resampled on worker threads, the cache updated here."""
        indices = [self._frame_index(int(t)) for t in t_ns]
        keys = [(i, camera.name, camera.width, camera.height, self.profile.edge_rel)
                for i in indices]  # fmt: skip
        missing = list(dict.fromkeys((k, i) for k, i in zip(keys, indices, strict=True)
                                     if k not in self._frames))  # fmt: skip
        if missing:
            bil, inside = self._bilinear(camera), self._inside(camera)  # built here, once
            made = _map_threads(lambda ki: self._make_true_frame(ki[1], bil, inside), missing)
            computed = {k: f for (k, _), f in zip(missing, made, strict=True)}
        else:
            computed = {}
        out = []
        for key in keys:
            frame = self._frames.get(key)
            if frame is None:
                frame = computed[key]
                self._frames[key] = frame
            else:
                self._frames.move_to_end(key)
            out.append(frame)
        while len(self._frames) > self._cache_frames:
            self._frames.popitem(last=False)
        return out

    def _true_frame(self, t_ns: int, camera) -> _TrueFrame:
        """True depth on the grid with its edge / sky masks, cached per frame."""
        return self._true_frames(np.array([t_ns], np.int64), camera)[0]

    def _make_true_frame(self, i: int, bil, inside: np.ndarray) -> _TrueFrame:
        """Frame i's true depth resampled onto the grid (any thread: touches no cache)."""
        raw = self.sequence.calib.camera
        depth = self.sequence.frames.load_depth(i)
        if depth.shape != (raw.height, raw.width):
            raise DataError(
                self.sequence.frames.depth_paths[i], None, f"{raw.width}x{raw.height} depth"
            )
        hole = depth <= 0
        invd = np.zeros_like(depth, dtype=np.float32)  # 1 / depth, 0 on holes
        np.divide(1.0, depth, out=invd, where=~hole)
        # a raw pixel is on an edge when its 3x3 neighbourhood spans a relative step
        hi = cv2.dilate(invd, np.ones((3, 3), np.uint8))
        lo = cv2.erode(invd, np.ones((3, 3), np.uint8))
        raw_edge = ((hi - lo) > self.profile.edge_rel * hi) & ~hole
        # bilinear in inverse depth: exact for planes in a pinhole image, and across a depth
        # edge it gives the in-between values that real models show as flying pixels
        invd_g = bil.sample(invd)
        edge_g = bil.touches(raw_edge)  # == bilinear(edge) > 0
        hole_any = bil.touches(hole)  # == bilinear(hole) > 0
        sky = np.zeros_like(hole_any)
        if hole_any.any():  # bilinear(hole) > 0.5, evaluated where it is not 0
            sky[hole_any] = bil.sample(hole.astype(np.float32), hole_any) > 0.5
        edge_g |= hole_any & ~sky  # cells that mix scene and sky
        scene = (invd_g > 0) & ~sky & inside
        d = np.zeros_like(invd_g)
        np.divide(1.0, invd_g, out=d, where=scene)
        edge_g &= inside
        sky &= inside
        return _TrueFrame(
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

    def _bilinear(self, camera) -> _Bilinear:
        """Bilinear sampler raw image -> grid (numpy, bit-reproducible), cached per camera."""
        raw = self.sequence.calib.camera
        key = (raw.key(), camera.name, camera.width, camera.height, camera.fx, camera.fy,
               camera.cx, camera.cy)  # fmt: skip
        if key not in _BILINEAR:  # shared by the emulators of a camera (tables only)
            map_x, map_y = camera.remap_maps(raw)
            while len(_BILINEAR) >= 4:
                _BILINEAR.pop(next(iter(_BILINEAR)), None)
            _BILINEAR[key] = _Bilinear(map_x, map_y, raw.width, raw.height)
        return _BILINEAR[key]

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
        """R_C0_Ci [N,3,3], p_C0_Ci [N,3] from the ground truth and the world's T_I_C at the
        images' true times (the world calibration; the nominal one without)."""
        gt = self.sequence.gt
        t_true = np.asarray(t_ns, dtype=np.int64) + self._offset_ns
        R_G_I = gt.rotation(t_true).as_matrix()
        p_G_I = gt.position(t_true)
        R_I_C, p_I_C = self._R_I_C, self._p_I_C
        R_G_C = R_G_I @ R_I_C
        p_G_C = p_G_I + R_G_I @ p_I_C
        R_C0_G = R_G_C[0].T
        return R_C0_G[None] @ R_G_C, (p_G_C - p_G_C[0]) @ R_C0_G.T

    def _rotations(self, t_ns: np.ndarray) -> np.ndarray:
        return self._relative_poses(t_ns)[0]

    def _texture(self, images: np.ndarray, camera) -> np.ndarray:
        """Texture in [0, 1] per cell: smoothed image gradient magnitude / grad_ref."""
        out = np.empty((images.shape[0], camera.height, camera.width), np.float32)
        for i, img in enumerate(images):
            out[i] = self._texture1(img)
        return out

    def _texture1(self, img: np.ndarray, noise_model: tuple | None = None) -> np.ndarray:
        """Texture of one grid image [H,W] uint8 (see _texture). noise_model (from
        _noise_model): the smoothed gradient magnitude that sensor noise alone gives is
        removed first, so that noise is not read as texture."""
        # integer Sobel and box filter: exact, so confidences are bit-reproducible
        gx = cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3).astype(np.float32)
        gy = cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3).astype(np.float32)
        mag = np.sqrt(gx * gx + gy * gy).astype(np.uint16)
        mag = cv2.blur(mag, (5, 5)).astype(np.float32)
        if noise_model is not None:
            unit, a, b = noise_model
            level = cv2.blur(img, (5, 5)).astype(np.float32)
            sigma = np.sqrt(np.float32(a) * level + np.float32(b))
            mag = np.maximum(mag - np.float32(NOISE_FLOOR_MARGIN) * unit * sigma, 0.0)
        return np.minimum(mag * np.float32(1.0 / self.profile.grad_ref), 1.0)

    def _noise_model(self, camera, t_ns: int) -> tuple | None:
        """(unit [H,W], a, b) of the frame at t_ns, or None for a noise-free sequence: the
        sensor noise std of a cell of grey level mu is sqrt(a mu + b), a = g / K,
        b = (g sigma_r)^2 (the spec's Poisson-Gaussian model at the frame's gain g), and
        unit the smoothed Sobel magnitude unit white noise in the raw image gives on the
        grid (_unit_floor)."""
        image = (self.sequence.spec or {}).get("image") or {}
        if self._formation is None or not image.get("noise"):
            return None
        gain = float(self._formation["gain"][self._frame_index(int(t_ns))])
        a = gain / float(image["electrons_per_dn"])
        b = (gain * float(image["read_noise_dn"])) ** 2
        return self._unit_floor(camera), a, b

    def _unit_floor(self, camera) -> np.ndarray:
        """Mean smoothed Sobel magnitude [H,W] on the grid of unit-std white noise in the raw
        image (the texture measure's response to noise; the grid's interpolation smooths
        the noise, by an amount that varies over the grid). Measured once per camera on a
        fixed noise image."""
        key = ("unit_floor", camera.name, camera.width, camera.height, camera.fx, camera.cx)
        if key not in self._static:
            raw = self.sequence.calib.camera
            white = np.random.default_rng(0).standard_normal((raw.height, raw.width))
            g = camera.remap(white.astype(np.float32), raw)
            gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
            gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
            mag = cv2.blur(np.sqrt(gx * gx + gy * gy), (5, 5))
            self._static[key] = cv2.blur(mag, (31, 31)).astype(np.float32)
        return self._static[key]

    def _smooth_coarse(self, rng: np.random.Generator, N: int) -> list[np.ndarray]:
        """The coarse random grids of _smooth_fields (their draws, in the same order)."""
        c = max(2, self.profile.smooth_cells)
        a = self.profile.depth_smooth_shared
        shared = rng.standard_normal((c, c)).astype(np.float32)
        out = []
        for _ in range(N):
            own = rng.standard_normal((c, c)).astype(np.float32)
            out.append(self.profile.depth_smooth * (np.sqrt(a) * shared + np.sqrt(1.0 - a) * own))
        return out

    def _smooth_fields(self, rng: np.random.Generator, N: int, H: int, W: int) -> np.ndarray:
        """1 + low-frequency relative depth error [N,H,W]: coarse random grid, cubic upsampled;
        a fraction depth_smooth_shared of it is common to all frames of the window."""
        out = np.empty((N, H, W), np.float32)
        for i, coarse in enumerate(self._smooth_coarse(rng, N)):
            out[i] = cv2.resize(coarse + 1.0, (W, H), interpolation=cv2.INTER_CUBIC)
        return out


#: Texture from noise alone is removed up to this many times its mean (the mean of a 5x5
#: smoothed magnitude fluctuates by ~20 % around it): blank noisy walls read texture 0.
NOISE_FLOOR_MARGIN = float(REGISTRY.value("emulator.noise_floor_margin"))

#: _Bilinear per (raw camera, grid), a few kept: they depend on the cameras only
_BILINEAR: dict[tuple, _Bilinear] = {}


def _worker_pool():
    """The threads that decode keyframe images (types._decode_pool), shared."""
    from ffinit_core.types import _decode_pool

    return _decode_pool()


def _map_threads(fn, items: list) -> list:
    """[fn(item) for item in items] on the worker threads (the work releases the GIL)."""
    if len(items) <= 1:
        return [fn(item) for item in items]
    return list(_worker_pool().map(fn, items))
