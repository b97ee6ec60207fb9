"""Image formation of one sequence: exposure, motion blur, sensor noise, 8 bits, per frame.

``ImageFormation(image_spec, renderer, pose_at, seed).frame(i, t_s)`` gives frame i at time
t_s (mid-exposure): the mid-exposure render (its depth is the frame's depth, its radiance the
auto-exposure's metering), the exposure and gain (sim/sensor.py ExposureControl), the
radiance integrated over the exposure (sim/motion_blur.py), then vignetting, Poisson-Gaussian
noise and quantization (sim/sensor.py). Frames must come in order (auto exposure follows the
previous frame); the noise of frame i is drawn from a generator seeded with (seed, i), so
a sequence is the same bytes on every run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ffinit_core.io.image_formation import RECORD_FILE, RECORD_HEADER, read_records
from ffinit_core.sim.motion_blur import Pose, blurred_radiance
from ffinit_core.sim.render import Renderer
from ffinit_core.sim.sensor import (
    ExposureControl,
    SensorParams,
    expose,
    metered_mean,
    vignetting_map,
)

__all__ = ["RECORD_FILE", "RECORD_HEADER", "FrameRecord", "ImageFormation", "read_records"]


@dataclass(frozen=True)
class FrameRecord:
    """What formed a frame: exposure [s] and gain, the image motion during the exposure
    (median and 95th percentile, px), ray-cast sub-frames and blur samples, and the mean
    grey level the auto-exposure metered (noise-free)."""

    exposure_s: float
    gain: float
    blur_px: float
    blur_p95_px: float
    renders: int
    samples: int
    metered_dn: float


class ImageFormation:
    """Per-frame images of a sequence (module docstring). image: the normalized spec's
    image section (enabled); pose_at(t_s) -> (R_G_C, p_G_C) of the camera at t_s."""

    def __init__(
        self,
        image: dict,
        renderer: Renderer,
        pose_at: Callable[[float], Pose],
        seed: int,
    ):
        self.image = image
        self.params = SensorParams.from_spec(image)
        self.renderer = renderer
        self.pose_at = pose_at
        self.seed = int(seed)
        cam = renderer.camera
        prm = self.params
        self.vignette = vignetting_map(
            renderer.rays_C, prm.vignetting, (cam.height, cam.width), prm.vignette_profile,
            prm.vignette_step_px, (float(cam.intrinsics[2]), float(cam.intrinsics[3])),
        )  # fmt: skip
        self.exposure = ExposureControl(self.params)

    def frame(self, i: int, t_s: float) -> tuple[np.ndarray, np.ndarray, FrameRecord]:
        """(image uint8 [H,W], z-depth float32 [H,W] at mid-exposure, record) of frame i."""
        p = self.params
        mid = self.renderer.render_radiance(*self.pose_at(t_s))
        first = None
        if p.exposure == "auto" and i == 0:
            first = metered_mean(mid[0], self.vignette, p.scale(p.ref_exposure_s, 1.0), False)
        exposure_s, gain = self.exposure.settings(first)
        if self.image["blur"]:
            radiance, info = blurred_radiance(
                lambda pose: self.renderer.render_radiance(*pose),
                self.renderer.camera,
                self.renderer.rays_C,
                self.pose_at,
                t_s,
                exposure_s,
                mid,
                self.image["blur_step_px"],
                self.image["blur_max_renders"],
            )
        else:
            radiance, info = mid[0], None
        metered = metered_mean(mid[0], self.vignette, p.scale(exposure_s, gain))
        self.exposure.update(metered)
        rng = np.random.default_rng([self.seed, int(i), 13])
        img = expose(radiance, self.vignette, p, exposure_s, gain, rng)
        record = FrameRecord(
            exposure_s,
            gain,
            info.blur_px if info else 0.0,
            info.blur_p95_px if info else 0.0,
            info.renders if info else 1,
            info.samples if info else 1,
            metered,
        )
        return img, mid[1], record


def format_records(t_ns: np.ndarray, records: list[FrameRecord]) -> str:
    """The image_formation.csv text (RECORD_HEADER) of frames at t_ns."""
    rows = [
        f"{int(t)},{int(round(r.exposure_s * 1e9))},{r.gain:.6g},{r.blur_px:.4f},"
        f"{r.blur_p95_px:.4f},{r.renders},{r.samples},{r.metered_dn:.3f}"
        for t, r in zip(t_ns, records, strict=True)
    ]
    return RECORD_HEADER + "\n" + "\n".join(rows) + "\n"
