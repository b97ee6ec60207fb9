"""--seq resolution: paths, real sequences under --data-root, shipped samples."""

from __future__ import annotations

import numpy as np
import pytest
from test_io_helpers import EUROC_CLIP, write_asl

from ffinit_core.errors import DataError
from ffinit_core.io import catalog
from ffinit_core.io.catalog import list_sequences, load_sequence, resolve_sequence


@pytest.fixture
def data_root(tmp_path):
    """A data root with an EuRoC sequence (a link to the real clip) and a TUM-VI one."""
    root = tmp_path / "datasets"
    root.mkdir()
    (root / "V1_01_easy").symlink_to(EUROC_CLIP, target_is_directory=True)
    write_asl(root / "dataset-room1_512_16", size=(512, 512), gt_cols=8, calib="camchain")
    (root / "notes").mkdir()  # not a sequence
    return root


@pytest.fixture
def samples(tmp_path, monkeypatch):
    """A sample_data folder with 'room1' (spec only) and 'shipped' (frames included)."""
    sample_data = tmp_path / "sample_data"
    (sample_data / "room1").mkdir(parents=True)
    (sample_data / "room1" / "spec.yaml").write_text("name: room1\nrig: tumvi\n")
    write_asl(sample_data / "shipped", size=(512, 512), gt_cols=17, calib="camchain")
    rendered = write_asl(sample_data / "room1" / "render", size=(512, 512), calib="camchain")
    (rendered / "spec.yaml").write_text("name: room1\nrig: tumvi\n")
    calls = []

    def fake_ensure_rendered(sample_dir, progress=True):
        calls.append(sample_dir)
        return rendered

    monkeypatch.setattr(catalog, "SAMPLE_DATA", sample_data)
    monkeypatch.setattr(catalog, "_SAMPLE_RENDERER", fake_ensure_rendered)
    return sample_data, rendered, calls


@pytest.mark.shared_data
def test_path_to_folder_or_mav0():
    a = load_sequence(str(EUROC_CLIP))
    b = load_sequence(EUROC_CLIP / "mav0")
    assert len(a.frames) == len(b.frames) == 40 and a.dataset == "euroc"


@pytest.mark.shared_data
def test_real_names_under_data_root(data_root):
    seq = load_sequence("V1_01_easy", data_root=data_root)
    assert seq.dataset == "euroc" and len(seq.frames) == 40
    assert resolve_sequence("room1", data_root) == data_root / "dataset-room1_512_16"
    assert load_sequence("dataset-room1_512_16", data_root).dataset == "tumvi"


@pytest.mark.shared_data
def test_real_sequence_takes_precedence_over_sample(data_root, samples):
    _, rendered, calls = samples
    assert resolve_sequence("room1", data_root) == data_root / "dataset-room1_512_16"
    assert calls == []
    # Without the data root the sample is rendered on demand by the simulator.
    seq = load_sequence("room1")
    assert calls == [catalog.SAMPLE_DATA / "room1"]
    assert seq.root == rendered and seq.name == "room1" and seq.synthetic


@pytest.mark.shared_data
def test_sample_with_shipped_frames_is_read_directly(samples):
    sample_data, _, calls = samples
    seq = load_sequence("shipped")
    assert seq.root == sample_data / "shipped" and calls == []
    np.testing.assert_allclose(seq.gt.b_g[0], [0.01, 0.02, 0.03])


@pytest.mark.shared_data
def test_data_root_from_environment(data_root, monkeypatch):
    monkeypatch.setenv(catalog.DATA_ROOT_ENV, str(data_root))
    assert resolve_sequence("V1_01_easy") == data_root / "V1_01_easy"


@pytest.mark.shared_data
def test_list_sequences(data_root, samples):
    names = list_sequences(data_root)
    assert names == ["V1_01_easy", "dataset-room1_512_16", "room1", "shipped"]
    assert list_sequences() == ["room1", "shipped"]


@pytest.mark.shared_data
def test_unknown_name_lists_known_names(data_root, samples):
    with pytest.raises(DataError) as info:
        load_sequence("room9", data_root=data_root)
    msg = str(info.value)
    assert "room9" in msg and "V1_01_easy" in msg and "shipped" in msg


def test_bad_data_root_and_bad_path(tmp_path):
    with pytest.raises(DataError, match="data-root"):
        load_sequence("room1", data_root=tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="mav0"):
        load_sequence(str(tmp_path / "empty"))
