"""Real feed-forward models behind the point-map protocol, imported lazily (torch optional).

``make_real_model("da3" | "da3:<preset>" | "vggt" | "pi3", weights=None, device="auto",
allow_download=False)`` builds an adapter; importing this package never imports torch.
The pure-numpy conversions live in ``convert`` and are usable (and tested) without torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ffinit_core.errors import ConfigError

REAL_MODELS = ("da3", "vggt", "pi3")


def check_spec(spec: str) -> None:
    """ConfigError unless ``spec`` names a real model (checked before any heavy import)."""
    name, _, variant = spec.partition(":")
    if name not in REAL_MODELS or (variant and name != "da3"):
        raise ConfigError("model", spec, "da3, da3:<preset>, vggt or pi3 (or emulator:<profile>)")


def make_real_model(
    spec: str,
    weights: Path | str | None = None,
    device: str = "auto",
    allow_download: bool = False,
    **options: Any,
) -> Any:
    """An adapter for ``spec`` (``da3[:preset]``, ``vggt``, ``pi3``): a PointMapModel."""
    check_spec(spec)
    name, _, variant = spec.partition(":")
    if name == "da3":
        from ffinit_core.models.adapters.da3 import DA3Adapter

        return DA3Adapter(variant or None, weights, device, allow_download, **options)
    if name == "vggt" and not variant:
        from ffinit_core.models.adapters.vggt import VGGTAdapter

        return VGGTAdapter(weights, device, allow_download, **options)
    if name == "pi3" and not variant:
        from ffinit_core.models.adapters.pi3 import Pi3XAdapter

        return Pi3XAdapter(weights, device, allow_download, **options)
    raise AssertionError(spec)  # check_spec covers every name
