"""Session fixtures shared by every test: small rendered synthetic sequences.

``sim_dir(...)`` renders a sequence once per session per argument set and returns the folder
holding mav0/; ``sim_seq(...)`` returns it read back as a ``types.Sequence``. Arguments:
scene (room | lowtex | repetitive | outdoor), duration_s, imu_noise (white noise on/off),
bias (initial biases and their random walk on/off), rig (tumvi | euroc), seed (motion, IMU
and scene seeds), trajectory (None: handheld; or a replay dict {type: replay, gt_file,
start_s}). A 3 s TUM-VI sequence renders in a few seconds.
"""

from __future__ import annotations

import os

# One OpenBLAS thread, as the app's entry points (app/__init__.py): set before anything
# imports numpy, so the tests run the numbers the CLIs run.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The real data beside the repository (README, "Real data"): never copied into it, so a
#: clone alone has none.
SHARED_DATA = ROOT.parent / "shared" / "data"
ROOM1_GT = SHARED_DATA / "tumvi_gt" / "dataset-room1_512_16.csv"
SHARED_DATA_MISSING = (
    f"the real data folder {SHARED_DATA} is not here (TUM-VI room1-3 and EuRoC V1 ground "
    "truth, the TUM-VI calibration, a 2 s EuRoC V1_01 clip; README, 'Real data')"
)


def require_shared_data() -> None:
    """A test that reads the real data: skipped without the folder, failed under CI (the
    ``CI`` environment variable set, not ``false`` / ``0``), where it must be there."""
    if SHARED_DATA.is_dir():
        return
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        pytest.fail(f"CI: {SHARED_DATA_MISSING}", pytrace=False)
    pytest.skip(SHARED_DATA_MISSING)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """``@pytest.mark.shared_data`` (a test, a class, ``pytestmark`` of a module): the test
    reads ../shared/data; checked before its fixtures, which may read it too."""
    if item.get_closest_marker("shared_data") is not None:
        require_shared_data()


def sim_spec(
    scene: str = "room",
    duration_s: float = 3.0,
    imu_noise: bool = True,
    bias: bool = True,
    rig: str = "tumvi",
    seed: int = 0,
    trajectory: dict | None = None,
) -> dict:
    """The simulator spec the fixtures render (also usable directly with sim.generate)."""
    return {
        "name": f"test_{rig}_{scene}_{seed}",
        "rig": rig,
        "scene": scene,
        "duration_s": duration_s,
        "trajectory": dict(trajectory) if trajectory else {"type": "handheld", "seed": seed},
        "imu": {"noise": imu_noise, "initial_bias": bias, "bias_walk": bias},
        "seeds": {"motion": seed, "imu": seed, "scene": seed},
    }


@pytest.fixture(scope="session")
def sim_dir(tmp_path_factory):
    """Factory: sim_dir(scene="room", duration_s=3.0, imu_noise=True, bias=True,
    rig="tumvi", seed=0, trajectory=None) -> Path of the folder holding mav0/."""
    from ffinit_core.sim import generate

    cache: dict[str, Path] = {}

    def make(**kwargs) -> Path:
        spec = sim_spec(**kwargs)
        key = repr(sorted(spec.items()))
        if key not in cache:
            out = tmp_path_factory.mktemp("sim") / spec["name"]
            cache[key] = generate(spec, out)
        return cache[key]

    return make


@pytest.fixture(scope="session")
def sim_seq(sim_dir):
    """Factory with sim_dir's arguments -> the sequence read back (types.Sequence)."""
    from ffinit_core.io.asl import read_sequence

    return lambda **kwargs: read_sequence(sim_dir(**kwargs))


def pytest_sessionstart(session: pytest.Session) -> None:
    """Render the room1 sample once, before the first test (and before xdist starts its
    workers; their sessions skip this). Many tests load it by name; without this the first of
    them renders it, on its own clock and with the progress in its captured output (CI, fresh
    machine: a one-line-error test read 217 lines of render progress)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    from ffinit_core.sim.samples import ensure_rendered

    ensure_rendered(ROOT / "sample_data" / "room1", progress=False)
