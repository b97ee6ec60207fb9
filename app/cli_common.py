"""What every ffinit command line shares."""

from __future__ import annotations

import argparse


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (no usage block), exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


#: --option -> InitConfig field: the short names every CLI accepts for the common parameters
#: (ffinit-run, ffinit-viz; ffinit-eval and ffinit-predict name the same few alike).
PARAM_OPTIONS: dict[str, tuple[str, type]] = {
    "K": ("K", int),
    "window": ("window_s", float),
    "keyframes": ("keyframes", int),
    "conf-threshold": ("conf_threshold", float),
    "min-rotation": ("min_rotation_deg", float),
    "min-samples": ("min_samples", int),
    "ransac-iterations": ("ransac_iterations", int),
    "ransac-samples": ("ransac_samples_per_frame", int),
    "ransac-threshold": ("ransac_threshold", float),
    "ransac-select": ("ransac_select", str),
    "max-linear-residual": ("max_linear_residual", float),
    "grid": ("grid_n", int),
    "smoothness": ("smoothness_weight", float),
    "robust-loss": ("robust_loss", str),
}
