"""The paper's run catalogue: which configurations run over which groups of sequences.

A *run* is one configuration (model, options, methods) over one group of sequences, the unit
of resuming and of the work dir (``results.Workspace``). ``Run.params()`` names the run's
folder (hashed), so a field added here must leave the params of the existing runs as they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: The twins of the paper's sequences (sample_data/twin_*) and the degraded set.
GROUPS: dict[str, tuple[str, ...]] = {
    "tumvi": ("twin_room1", "twin_room2", "twin_room3"),
    "euroc": ("twin_V1_01", "twin_V1_02", "twin_V1_03"),
    "degraded": ("office_01", "office_02", "printer_01", "printer_02", "lift_01", "lift_02",
                 "outdoor_01", "outdoor_02", "outdoor_03", "outdoor_04"),
}  # fmt: skip
#: The paper's column of each twin.
PAPER_SEQ = {f"twin_room{i}": f"room{i}" for i in (1, 2, 3)} | {
    f"twin_V1_0{i}": f"V1_0{i}" for i in (1, 2, 3)
}
#: Paper column / row label -> registered method.
METHOD_OF = {
    "Dong-Si": "dongsi", "Dep.(AB)": "dep_ab", "Dep.(Const.)": "dep_const",
    "Ours (SC)": "sc", "Ours (FF)": "ff", "LC": "lc",
}  # fmt: skip


@dataclass(frozen=True)
class Run:
    """One configuration over one group: the unit of resuming and of the work dir."""

    name: str
    group: str
    methods: tuple[str, ...]
    model: str = "vggt"
    overrides: tuple[tuple[str, Any], ...] = ()
    segment_s: float = 10.0
    attempt_every: int = 1  # attempt at every n-th camera frame (PipelineSource.frame_stride)
    track: bool = False  # the paper's SR needs the VIO tracking (issue 12), when available

    def params(self) -> dict:
        return {"group": self.group, "methods": list(self.methods), "model": self.model,
                "overrides": dict(self.overrides), "segment_s": self.segment_s,
                "attempt_every": self.attempt_every, "track": self.track}  # fmt: skip


ALL5 = ("ff", "sc", "dongsi", "dep_ab", "dep_const")
SELF5 = ("ff", "dep_const", "dep_ab", "dongsi", "lc")
# The paper's self-collected protocol is one initialization per ~25 s sequence with a 2 s
# window: one segment over the whole sequence (the remainder rule gives one when it is longer
# than the sequence).
RUNS: tuple[Run, ...] = (
    Run("tumvi_vggt", "tumvi", ALL5, track=True),
    Run("euroc_vggt", "euroc", ALL5, track=True),
    Run("degraded_2s", "degraded", SELF5, overrides=(("window", 2.0),), segment_s=30.0,
        attempt_every=3, track=True),
    Run("tumvi_vggt_noransac", "tumvi", ("ff",), overrides=(("ransac", False),)),
    Run("euroc_vggt_noransac", "euroc", ("ff",), overrides=(("ransac", False),)),
    Run("tumvi_vggt_grid1", "tumvi", ("ff",), overrides=(("grid", 1),)),
    Run("tumvi_vggt_w1.0", "tumvi", ("ff", "sc", "lc"), overrides=(("window", 1.0),)),
    Run("tumvi_vggt_w1.5", "tumvi", ("ff", "sc"), overrides=(("window", 1.5),)),
    Run("tumvi_vggt_w2.0", "tumvi", ("ff", "sc"), overrides=(("window", 2.0),)),
    *(Run(f"tumvi_vggt_K{k}", "tumvi", ("ff",), overrides=(("K", k),))
      for k in (10, 20, 50, 200, 500, 1000)),
    Run("tumvi_pi3", "tumvi", ("ff",), model="pi3"),
    Run("tumvi_pi3_noransac", "tumvi", ("ff",), model="pi3", overrides=(("ransac", False),)),
    Run("tumvi_pi3_grid1", "tumvi", ("ff",), model="pi3", overrides=(("grid", 1),)),
    *(Run(f"tumvi_pi3_K{k}", "tumvi", ("ff",), model="pi3", overrides=(("K", k),))
      for k in (20, 50, 200, 500, 1000)),
)  # fmt: skip
RUN_BY_NAME = {r.name: r for r in RUNS}
