"""Analytic scenes: axis-aligned boxes with procedural texture, sized around a trajectory.

A scene is a list of boxes. The room is one box seen from the inside; furniture, posters,
the outdoor ground slab and buildings are boxes seen from the outside. Every surface is
axis-aligned, so a hit point has two in-plane coordinates, and the texture is a
deterministic function of (box, face axis, in-plane coordinates): the same 3D point has the
same brightness in every view, which keeps KLT and photometric checks honest.

Kinds: room (structured, multi-scale texture), lowtex (nearly uniform walls), repetitive
(periodic tiles), outdoor (ground + buildings, sky = no hit: depth 0, bright flat image), and
the scenes of the paper's self-collected table: office (structured, deep, cluttered), printer
(blank walls, a few objects with a periodic pattern), lift (a small cabin with almost no
texture), outdoor_far (distant buildings, open sky) and open_sky (a few low buildings far
away: mostly sky).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from ffinit_core.errors import ConfigError
from ffinit_core.world import REGISTRY

SCENES = (
    "room", "lowtex", "repetitive", "outdoor", "office", "printer", "lift", "outdoor_far",
    "open_sky",
)  # fmt: skip
TEXEL_M = float(REGISTRY.value("texture.texel_m"))  # texture resolution on surfaces
TEX_SIZE = 2048  # texels per side (periodic): 10.24 m before the pattern repeats


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box lo..hi [3] (m). inside: seen from within (the room).

    albedo: base grey level (0..255); contrast: texture amplitude (grey levels per unit of
    the texture's std); offset [2]: texel offset, so faces do not share one patch;
    pattern: 'noise' | 'tiles'.
    """

    lo: np.ndarray
    hi: np.ndarray
    inside: bool
    albedo: float
    contrast: float
    offset: np.ndarray
    pattern: str = "noise"


@dataclass(frozen=True, eq=False)
class Scene:
    """Boxes, the periodic texture [TEX_SIZE, TEX_SIZE] float32 (zero mean, unit std),
    its mip levels (each halving the resolution), and the sky level (no hit)."""

    kind: str
    boxes: list[Box]
    texture: np.ndarray
    mips: list[np.ndarray] = field(default_factory=list)
    sky: float = 235.0
    tile_m: float = 0.25


@dataclass(frozen=True)
class Texture:
    """The surface texture's statistics: periodic pink noise with amplitude ~ wavelength^slope
    between min_wavelength_m and max_wavelength_m, mixed with a soft threshold of itself
    (edge_mix: weight of tanh(2.5 x), crisp blob edges) and normalized to unit std. Defaults:
    the registry's ``texture.*``."""

    slope: float = float(REGISTRY.value("texture.slope"))
    min_wavelength_m: float = float(REGISTRY.value("texture.min_wavelength_m"))
    max_wavelength_m: float = float(REGISTRY.value("texture.max_wavelength_m"))
    edge_mix: float = float(REGISTRY.value("texture.edge_mix"))


@dataclass(frozen=True)
class SceneParams:
    """What a scene is built with besides its kind and seed (registry ``texture.*``,
    ``scene.*``): the texture; contrast: of the walls (and furniture) of the room kinds and
    the self-collected indoor scenes (None: the kind's registry value); the room's margin
    beyond the motion, the objects' clearance from it, the sky's grey level, the tiles'
    period (None: the kind's registry value)."""

    texture: Texture = Texture()
    contrast: float | None = None
    room_margin_m: float = float(REGISTRY.value("scene.room_margin_m"))
    clearance_m: float = float(REGISTRY.value("scene.clearance_m"))
    sky_level: float = float(REGISTRY.value("scene.sky_level"))
    tile_m: float | None = None

    def wall_contrast(self, kind: str) -> float | None:
        if self.contrast is not None:
            return self.contrast
        if REGISTRY.has("texture.contrast", kind):
            return float(REGISTRY.value("texture.contrast", {"scene": kind}))
        return None

    def tiles(self, kind: str) -> float:
        return (
            float(REGISTRY.value("scene.tile_m", {"scene": kind}))
            if self.tile_m is None
            else self.tile_m
        )


@functools.lru_cache(maxsize=4)
def texture_pyramid(seed: int, texture: Texture = Texture()) -> tuple[np.ndarray, ...]:
    """Periodic multi-scale noise (texture's band and slope) as a mip pyramid: level L has
    TEX_SIZE / 2^L texels per side and, from level 1, no wavelength below 4 of its texels (cut in
    the spectrum, so every level is the same pattern). Cached per (seed, texture); the arrays
    are read-only."""
    import scipy.fft

    n = TEX_SIZE
    white = np.random.default_rng([seed, 8]).standard_normal((n, n)).astype(np.float32)
    F = scipy.fft.rfft2(white, workers=2)
    f = np.hypot(np.fft.rfftfreq(n)[None, :], np.fft.fftfreq(n)[:, None]) / TEXEL_M  # 1/m
    band = (f > 1 / texture.max_wavelength_m) & (f < 1 / texture.min_wavelength_m)
    F = F * np.where(band, np.maximum(f, 1e-9) ** -texture.slope, 0.0).astype(np.float32)
    levels: list[np.ndarray] = []
    scale = 1.0
    w = np.float32(texture.edge_mix)
    for lvl in range(5):
        m = n >> lvl
        if lvl == 0:
            F_l = F
        else:  # the low-frequency block of the spectrum, finer scales removed
            F_l = np.concatenate([F[: m // 2, : m // 2 + 1], F[n - m // 2 :, : m // 2 + 1]])
            f_l = np.concatenate([f[: m // 2, : m // 2 + 1], f[n - m // 2 :, : m // 2 + 1]])
            F_l = F_l * (f_l < 1 / (4 * TEXEL_M * 2**lvl))
        tex = scipy.fft.irfft2(F_l, s=(m, m), workers=2) * (m * m / (n * n))
        if lvl == 0:
            scale = 1.0 / tex.std()
        tex = tex * scale
        # A soft threshold of the same field adds crisp blob edges: corners for KLT.
        levels.append(((1 - w) * tex + w * np.tanh(2.5 * tex)).astype(np.float32))
    norm = np.float32(1.0 / levels[0].std())
    out = tuple(lv * norm for lv in levels)
    for lv in out:
        lv.setflags(write=False)
    return out


def _room_boxes(
    rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, kind: str, prm: SceneParams
) -> list[Box]:
    """The room around the trajectory box [lo, hi], plus furniture and posters along the
    walls (never inside the trajectory's box grown by the clearance)."""
    contrast = prm.wall_contrast(kind)
    margin, clearance = prm.room_margin_m, prm.clearance_m
    pattern = "tiles" if kind == "repetitive" else "noise"
    r_lo, r_hi = lo - margin, hi + margin
    boxes = [Box(r_lo, r_hi, True, 140.0, contrast, rng.uniform(0, TEX_SIZE, 2), pattern)]
    n_obj = 8 if kind != "lowtex" else 3
    for _ in range(n_obj):
        axis = int(rng.integers(0, 2))  # against a wall of x or y
        side = int(rng.integers(0, 2))
        b_lo, b_hi = np.empty(3), np.empty(3)
        depth = rng.uniform(0.3, margin - clearance)  # stays out of the keep-out box
        if side == 0:
            b_lo[axis], b_hi[axis] = r_lo[axis], r_lo[axis] + depth
        else:
            b_lo[axis], b_hi[axis] = r_hi[axis] - depth, r_hi[axis]
        other = 1 - axis
        width = rng.uniform(0.4, 1.6)
        c = rng.uniform(r_lo[other] + width / 2, r_hi[other] - width / 2)
        b_lo[other], b_hi[other] = c - width / 2, c + width / 2
        b_lo[2] = r_lo[2]
        b_hi[2] = r_lo[2] + rng.uniform(0.5, r_hi[2] - r_lo[2] - 0.3)
        albedo = float(rng.uniform(70, 200))
        boxes.append(Box(b_lo, b_hi, False, albedo, contrast, rng.uniform(0, TEX_SIZE, 2), pattern))
    # Thin posters on the walls (1 cm proud): strong texture even in the degraded rooms.
    n_post = 0 if kind == "lowtex" else 4
    for _ in range(n_post):
        axis, side = int(rng.integers(0, 2)), int(rng.integers(0, 2))
        other = 1 - axis
        b_lo, b_hi = np.empty(3), np.empty(3)
        wall = r_lo[axis] if side == 0 else r_hi[axis]
        b_lo[axis], b_hi[axis] = (wall, wall + 0.01) if side == 0 else (wall - 0.01, wall)
        w, h = rng.uniform(0.4, 1.0, 2)
        c = rng.uniform(r_lo[other] + w, r_hi[other] - w)
        z = rng.uniform(r_lo[2] + 1.0, r_hi[2] - 0.4 - h)
        b_lo[other], b_hi[other] = c - w / 2, c + w / 2
        b_lo[2], b_hi[2] = z, z + h
        boxes.append(Box(b_lo, b_hi, False, 120.0, 60.0, rng.uniform(0, TEX_SIZE, 2)))
    return boxes


def _outdoor_boxes(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> list[Box]:
    """A ground slab 1.5 m below the trajectory and buildings 6-25 m around it."""
    ground_z = lo[2] - 1.5
    centre = (lo + hi) / 2
    boxes = [
        Box(
            np.array([centre[0] - 45, centre[1] - 45, ground_z - 1.0]),
            np.array([centre[0] + 45, centre[1] + 45, ground_z]),
            False,
            110.0,
            30.0,
            rng.uniform(0, TEX_SIZE, 2),
        )
    ]
    for k in range(7):
        ang = 2 * np.pi * (k + rng.uniform(0.1, 0.9)) / 7
        size = rng.uniform(3.0, 10.0, 2)
        # 6-25 m between the trajectory's bounding circle and the building's.
        dist = (
            rng.uniform(6.0, 25.0) + np.linalg.norm(hi[:2] - lo[:2]) / 2 + np.linalg.norm(size) / 2
        )
        c = centre[:2] + dist * np.array([np.cos(ang), np.sin(ang)])
        height = rng.uniform(4.0, 15.0)
        boxes.append(
            Box(
                np.array([c[0] - size[0] / 2, c[1] - size[1] / 2, ground_z]),
                np.array([c[0] + size[0] / 2, c[1] + size[1] / 2, ground_z + height]),
                False,
                float(rng.uniform(80, 190)),
                35.0,
                rng.uniform(0, TEX_SIZE, 2),
            )
        )
    return boxes


def _box(lo, hi, albedo: float, contrast: float, rng, pattern: str = "noise") -> Box:
    """An outside-seen box with its own texture patch."""
    return Box(
        np.asarray(lo, float), np.asarray(hi, float), False, float(albedo), float(contrast),
        rng.uniform(0, TEX_SIZE, 2), pattern,
    )  # fmt: skip


def _against_wall(rng, r_lo, r_hi, depth_rng, width_rng, height_rng) -> tuple[np.ndarray, ...]:
    """lo, hi of a box standing on the floor against a random x or y wall of the room."""
    axis, side = int(rng.integers(0, 2)), int(rng.integers(0, 2))
    other = 1 - axis
    lo, hi = np.empty(3), np.empty(3)
    depth = rng.uniform(*depth_rng)
    if side == 0:
        lo[axis], hi[axis] = r_lo[axis], r_lo[axis] + depth
    else:
        lo[axis], hi[axis] = r_hi[axis] - depth, r_hi[axis]
    width = rng.uniform(*width_rng)
    c = rng.uniform(r_lo[other] + width / 2, r_hi[other] - width / 2)
    lo[other], hi[other] = c - width / 2, c + width / 2
    lo[2], hi[2] = r_lo[2], r_lo[2] + rng.uniform(*height_rng)
    return lo, hi


#: Rooms of the self-collected scenes: margin beyond the trajectory per axis [m] (x, y,
#: below, above) and wall albedo (their contrast: the registry's texture.contrast).
_INDOOR = {
    "office": ((2.4, 2.0, 1.2, 1.3), 150.0),
    "printer": ((1.8, 1.6, 1.2, 1.3), 200.0),
    "lift": ((0.5, 0.5, 1.15, 0.9), 150.0),
}


def _indoor_boxes(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, kind: str,
                  prm: SceneParams):  # fmt: skip
    """office: a deep room, textured walls, desks, shelves and posters (complex depth);
    printer: white near-blank walls, a copier and shelves whose fronts carry a periodic
    pattern (repetitive texture, few corners elsewhere); lift: a cabin a little larger than
    the motion, brushed-metal walls (almost no texture), a control panel and a handrail."""
    (mx, my, mdown, mup), wall_albedo = _INDOOR[kind]
    wall_contrast = prm.wall_contrast(kind)
    clearance = prm.clearance_m
    r_lo = lo - np.array([mx, my, mdown])
    r_hi = hi + np.array([mx, my, mup])
    boxes = [Box(r_lo, r_hi, True, wall_albedo, wall_contrast, rng.uniform(0, TEX_SIZE, 2))]
    if kind == "office":
        for _ in range(12):  # desks, cabinets, shelves along the walls
            b_lo, b_hi = _against_wall(
                rng, r_lo, r_hi, (0.4, mx - clearance), (0.5, 1.8), (0.7, 2.0)
            )
            boxes.append(_box(b_lo, b_hi, rng.uniform(60, 210), 40.0, rng))
        for _ in range(8):  # posters, screens, whiteboards on the walls
            b_lo, b_hi = _against_wall(rng, r_lo, r_hi, (0.01, 0.02), (0.3, 1.0), (0.3, 0.8))
            z = rng.uniform(r_lo[2] + 0.9, r_hi[2] - 1.0)
            b_lo[2], b_hi[2] = z, z + rng.uniform(0.3, 0.8)
            boxes.append(_box(b_lo, b_hi, rng.uniform(90, 170), 60.0, rng))
    elif kind == "printer":
        for _ in range(3):  # copier and paper shelves: periodic fronts
            b_lo, b_hi = _against_wall(
                rng, r_lo, r_hi, (0.4, mx - clearance), (0.5, 0.9), (0.8, 1.3)
            )
            boxes.append(_box(b_lo, b_hi, 150.0, 45.0, rng, "tiles"))
    else:  # lift
        panel_lo, panel_hi = np.empty(3), np.empty(3)
        panel_lo[0], panel_hi[0] = r_hi[0] - 0.01, r_hi[0]
        c = rng.uniform(r_lo[1] + 0.3, r_hi[1] - 0.3)
        panel_lo[1], panel_hi[1] = c - 0.1, c + 0.1
        panel_lo[2], panel_hi[2] = r_lo[2] + 0.9, r_lo[2] + 1.4
        boxes.append(_box(panel_lo, panel_hi, 90.0, 50.0, rng))
        rail_lo = np.array([r_lo[0], r_lo[1], r_lo[2] + 0.9])
        rail_hi = np.array([r_hi[0], r_lo[1] + 0.04, r_lo[2] + 0.94])
        boxes.append(_box(rail_lo, rail_hi, 200.0, 5.0, rng))
    return boxes


def _far_outdoor_boxes(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, kind: str):
    """outdoor_far: a 400 m ground and 8 buildings 15-70 m away, 6-30 m high (distant
    structure, much sky); open_sky: 3 low buildings 50-90 m away (mostly sky)."""
    ground_z = lo[2] - 1.5
    centre = (lo + hi) / 2
    half = 200.0
    boxes = [
        _box([centre[0] - half, centre[1] - half, ground_z - 1.0],
             [centre[0] + half, centre[1] + half, ground_z], 110.0, 30.0, rng),
    ]  # fmt: skip
    n, dist_rng, h_rng = (8, (15.0, 70.0), (6.0, 30.0)) if kind == "outdoor_far" else (
        3, (50.0, 90.0), (3.0, 8.0))  # fmt: skip
    for k in range(n):
        ang = 2 * np.pi * (k + rng.uniform(0.1, 0.9)) / n
        size = rng.uniform(6.0, 20.0, 2)
        dist = rng.uniform(*dist_rng) + np.linalg.norm(hi[:2] - lo[:2]) / 2
        c = centre[:2] + dist * np.array([np.cos(ang), np.sin(ang)])
        height = rng.uniform(*h_rng)
        boxes.append(
            _box([c[0] - size[0] / 2, c[1] - size[1] / 2, ground_z],
                 [c[0] + size[0] / 2, c[1] + size[1] / 2, ground_z + height],
                 rng.uniform(80, 190), 35.0, rng)
        )  # fmt: skip
    return boxes


def build_scene(
    kind: str, traj_lo: np.ndarray, traj_hi: np.ndarray, seed: int,
    params: SceneParams = SceneParams(),
) -> Scene:  # fmt: skip
    """The scene of kind around the trajectory's bounding box [traj_lo, traj_hi] (m)."""
    if kind not in SCENES:
        raise ConfigError("scene", kind, f"one of {list(SCENES)}")
    levels = texture_pyramid(int(seed), params.texture)
    boxes = scene_boxes(kind, traj_lo, traj_hi, seed, params)
    return Scene(kind, boxes, levels[0], list(levels), sky=params.sky_level,
                 tile_m=params.tiles(kind))  # fmt: skip


def scene_boxes(
    kind: str, traj_lo: np.ndarray, traj_hi: np.ndarray, seed: int,
    params: SceneParams = SceneParams(),
) -> list[Box]:  # fmt: skip
    """The geometry alone (no texture): the boxes of build_scene."""
    if kind not in SCENES:
        raise ConfigError("scene", kind, f"one of {list(SCENES)}")
    rng = np.random.default_rng([seed, 7])
    lo, hi = np.asarray(traj_lo, float), np.asarray(traj_hi, float)
    if kind == "outdoor":
        return _outdoor_boxes(rng, lo, hi)
    if kind in ("outdoor_far", "open_sky"):
        return _far_outdoor_boxes(rng, lo, hi, kind)
    if kind in _INDOOR:
        return _indoor_boxes(rng, lo, hi, kind, params)
    return _room_boxes(rng, lo, hi, kind, params)
