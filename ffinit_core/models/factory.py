"""Pick the point-map model for a run by name: an emulator profile or a cache replay.

``perfect``, ``vggt``, ``pi3`` (or ``emulator:<profile>``) give the emulator on the
sequence's true depth. With a cache folder, a plain name replays predictions made elsewhere
(e.g. real VGGT on a GPU machine) and never computes: ``CachedModel(None, dir, name)``; an
``emulator:<profile>`` name with a cache folder computes with the emulator and stores,
keyed also by the profile's parameters and the sequence's truth (``Emulator.cache_variant``).
"""

from __future__ import annotations

from pathlib import Path

from ffinit_core.errors import ConfigError
from ffinit_core.models.profiles import PROFILES, split_scale

#: Names make_model accepts without a cache folder.
EMULATOR_PROFILES: tuple[str, ...] = tuple(PROFILES)


def make_model(
    name: str,
    sequence,
    seed: int = 0,
    cache_dir: Path | str | None = None,
    cache_frames: int | None = None,
):
    """PointMapModel named `name` for `sequence` (ConfigError for unknown names);
    cache_frames: the emulator's true frames kept (None: its default, 64)."""
    frames = {} if cache_frames is None else {"cache_frames": int(cache_frames)}
    profile = name.removeprefix("emulator:")
    emulated = split_scale(profile)[0] in PROFILES  # vggt, or vggt@1.5: its errors scaled
    if cache_dir is not None:
        from ffinit_core.models.cache import CachedModel

        if name.startswith("emulator:") and emulated:
            from ffinit_core.models.emulator import Emulator

            inner = Emulator(sequence, profile, seed=seed, **frames)
            return CachedModel(inner, cache_dir, inner.name, variant=inner.cache_variant())
        return CachedModel(None, cache_dir, name)
    if not emulated:
        raise ConfigError(
            "model",
            name,
            f"an emulator profile ({', '.join(EMULATOR_PROFILES)}, or <profile>@<error scale>) "
            "or a real model name together with --cache DIR",
        )
    from ffinit_core.models.emulator import Emulator

    return Emulator(sequence, profile, seed=seed, **frames)
