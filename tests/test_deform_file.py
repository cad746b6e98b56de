"""The vertex-animation file of a deforming obstacle (baker/deform_file.py): round trip, linear
motion between poses, and a clear error for each way a file can be wrong."""

import numpy as np
import pytest

from baker import deform_file
from baker.deform_file import DeformFileError

FACES = np.array([[0, 1, 2]])


def _triangle_rising(path):
    times = np.array([0.0, 0.5, 1.0])
    base = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    points = np.stack([base + [0, 0, z] for z in (0.0, 1.0, 1.5)])
    deform_file.save(path, times, points, FACES)
    return deform_file.load(path)


def test_round_trip_and_linear_motion(tmp_path):
    anim = _triangle_rising(tmp_path / "a.npz")
    assert anim.points.shape == (3, 3, 3) and anim.faces.dtype == np.int64
    np.testing.assert_allclose(anim.pose(0.25)[:, 2], 0.5)
    np.testing.assert_allclose(anim.pose(0.75)[:, 2], 1.25)
    np.testing.assert_allclose(anim.velocity(0.25)[:, 2], 2.0)  # 1 m in 0.5 s
    np.testing.assert_allclose(anim.velocity(0.75)[:, 2], 1.0)
    # The pose holds outside the times, and so does nothing move there.
    np.testing.assert_allclose(anim.pose(-1.0)[:, 2], 0.0)
    np.testing.assert_allclose(anim.pose(9.0)[:, 2], 1.5)
    assert not anim.velocity(9.0).any() and not anim.velocity(-1.0).any()


def _write_raw(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


@pytest.mark.parametrize(
    ("arrays", "words"),
    [
        ({"times": [0.0], "points": np.zeros((1, 3, 3))}, "no array 'faces'"),
        ({"times": [0.0, 0.0], "points": np.zeros((2, 3, 3)), "faces": FACES}, "increasing"),
        ({"times": [0.0], "points": np.zeros((2, 3, 3)), "faces": FACES}, "shape"),
        ({"times": [0.0], "points": np.full((1, 3, 3), np.nan), "faces": FACES}, "NaN"),
        ({"times": [0.0], "points": np.zeros((1, 3, 3)), "faces": [[0, 1, 3]]}, "outside"),
    ],
)
def test_bad_files_are_named(tmp_path, arrays, words):
    path = _write_raw(tmp_path / "bad.npz", **arrays)
    with pytest.raises(DeformFileError, match=words) as e:
        deform_file.load(path)
    assert str(path) in str(e.value)


def test_not_an_npz_and_missing(tmp_path):
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(DeformFileError, match="not a readable"):
        deform_file.load(tmp_path / "text.npz")
    with pytest.raises(DeformFileError, match="no such file"):
        deform_file.load(tmp_path / "gone.npz")
