"""The ``.npz`` archive :mod:`workbench.npz` writes: what ``np.load`` and ``zipfile`` read, member for member."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from workbench import npz


def _members(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "smooth": np.cumsum(rng.normal(size=(5000, 3)), axis=0).astype(np.float32),
        "noise": rng.normal(size=20000),
        "bytes": rng.integers(0, 256, size=(4, 3000), dtype=np.uint8),
        "empty": np.zeros((0, 7)),
        "text": np.array("workbench-trace-compact-1"),
        "scalar": np.array(1.25),
        "steps": np.repeat(np.arange(50.0), 200),  # compresses well
    }


@pytest.mark.parametrize("write", [npz.deflated_zip, npz._zipfile])
def test_numpy_reads_back_every_member_exactly(write, tmp_path) -> None:
    arrays = _members(np.random.default_rng(7))
    data = write([(f"{k}.npy", npz.npy_bytes(v)) for k, v in arrays.items()], 6)
    (tmp_path / "a.npz").write_bytes(data)
    with np.load(tmp_path / "a.npz") as z:
        assert sorted(z.files) == sorted(arrays)
        for k, v in arrays.items():
            assert z[k].dtype == v.dtype and z[k].shape == v.shape and np.array_equal(z[k], v)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert zf.testzip() is None  # every member's CRC-32 checks
        infos = zf.infolist()
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in infos)
        steps = next(i for i in infos if i.filename == "steps.npy")
        assert steps.compress_size < 0.1 * steps.file_size  # deflated, not stored


def test_the_same_members_as_numpys_own_archive() -> None:
    arrays = _members(np.random.default_rng(3))
    ours = npz.deflated_zip([(f"{k}.npy", npz.npy_bytes(v)) for k, v in arrays.items()])
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    with zipfile.ZipFile(io.BytesIO(ours)) as a, zipfile.ZipFile(buf) as b:
        assert a.namelist() == b.namelist()
        for name in a.namelist():
            assert a.read(name) == b.read(name)  # the .npy bytes, header included


def test_a_deflate_level_is_honoured() -> None:
    data = np.cumsum(np.random.default_rng(1).normal(size=200_000)).astype(np.float32).tobytes()
    fast, small = (len(npz.deflated_zip([("x.npy", data)], level)) for level in (1, 9))
    assert small < fast
