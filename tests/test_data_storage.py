import numpy as np
import pytest
from _toy import random_trajectories

from dtpolicy.data import load_trajectories, save_trajectories
from dtpolicy.data.storage import DatasetError, read_metadata


def test_roundtrip_with_ragged_lengths(tmp_path):
    trajs = random_trajectories(2, 7) + random_trajectories(1, 4, seed=1)
    for i, t in enumerate(trajs):
        t.metadata = {"seed": i}
    path = save_trajectories(tmp_path / "d" / "x.npz", trajs, {"task": "toy", "behaviour": "expert"})
    loaded = load_trajectories(path)
    assert [len(t) for t in loaded] == [7, 7, 4]
    for a, b in zip(trajs, loaded, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.rewards, b.rewards)
    assert loaded[2].metadata == {"task": "toy", "behaviour": "expert", "seed": 2}
    assert read_metadata(path) == {"task": "toy", "behaviour": "expert"}
    with np.load(path, allow_pickle=False) as data:  # plain arrays, no pickle needed
        assert data["lengths"].tolist() == [7, 7, 4]


def test_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_trajectories(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(DatasetError, match="not a readable npz"):
        load_trajectories(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(DatasetError, match="lacks arrays"):
        load_trajectories(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="at least one"):
        save_trajectories(tmp_path / "e.npz", [])
