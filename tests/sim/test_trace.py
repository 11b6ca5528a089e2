"""Episode traces (:mod:`workbench.sim.trace`): columns, refusals, the compact encoding and its size."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.support.traces import short_trace
from workbench.plant.tasks import euler_xyz
from workbench.sim.runner import Episode
from workbench.sim.trace import (
    COLUMNS,
    COMPACT_FORMAT,
    RECORD,
    RECORD_WIDTH,
    Trace,
    TraceError,
    decode_column,
    encode_column,
    euler_rows,
)


def test_a_trace_of_no_step_saves_and_loads_in_both_layouts(tmp_path) -> None:
    from workbench.sim.trace import Trace

    empty = Trace.empty("failed", "reference X raised in reset()")
    for compact in (True, False):
        path = tmp_path / f"t{compact}.npz"
        empty.save(path, compact=compact)
        back = Trace.load(path)
        assert back.status == "failed" and back.reason == empty.reason and back.q.shape == (0, 10)


def test_trace_columns_are_defined_once(episode: Episode) -> None:
    """The record's layout and every trace array's width derive from the one column table."""
    tr = short_trace(episode)
    assert list(tr.arrays) == list(COLUMNS)
    for name, width in COLUMNS.items():
        assert getattr(tr, name).shape == ((len(tr.t),) if width is None else (len(tr.t), width)), name
    recorded = sorted(i for v in RECORD.values() for i in (range(v.start, v.stop) if isinstance(v, slice) else [v]))
    assert recorded == list(range(RECORD_WIDTH))  # the record's columns tile it without gaps or overlaps
    empty = Trace.empty("failed", "it broke")
    assert empty.status == "failed" and empty.reason == "it broke"
    assert all(v.shape[0] == 0 for v in empty.arrays.values())
    assert {k: v.shape[1:] for k, v in empty.arrays.items()} == {k: v.shape[1:] for k, v in tr.arrays.items()}


def test_trace_refuses_missing_and_ragged_arrays(episode: Episode, tmp_path) -> None:
    tr = short_trace(episode)
    arrays = tr.arrays
    with pytest.raises(TraceError, match="'e1'"):
        Trace(**{**arrays, "e1": arrays["e1"][:-1]})  # one row short
    with pytest.raises(TraceError, match="'u_p'"):
        Trace(**{**arrays, "u_p": arrays["u_p"][:, :2]})  # a column short
    with pytest.raises(TraceError, match="'cond' is missing"):
        Trace(**{k: v for k, v in arrays.items() if k != "cond"})
    path = tmp_path / "tr.npz"
    tr.save(path)
    back = Trace.load(path)
    assert (back.status, back.reason) == (tr.status, tr.reason)
    assert all(np.array_equal(back.arrays[k], v) for k, v in arrays.items())
    np.savez(path, **{k: v for k, v in arrays.items() if k != "euler"}, status="ok", reason="", wall_s=0.0)
    with pytest.raises(TraceError, match="'euler' is missing"):
        Trace.load(path)
    np.savez(path, **{**arrays, "q": arrays["q"][1:]}, status="ok", reason="", wall_s=0.0)
    with pytest.raises(TraceError, match="'q'"):
        Trace.load(path)


def test_euler_rows_equal_euler_xyz(rng) -> None:
    from scipy.spatial.transform import Rotation

    R = Rotation.random(200, random_state=3).as_matrix()
    R[:3] = Rotation.from_euler("ZYX", [[0.3, -math.pi / 2, 0.1], [1.0, math.pi / 2, 0.0], [0, 0, 0]]).as_matrix()
    rows = euler_rows(R.reshape(-1, 9))
    assert np.array_equal(rows, np.array([euler_xyz(r) for r in R]))


def test_compact_trace_is_float32_of_every_column_and_t_exact(sine_trace: Trace, tmp_path) -> None:
    sine_trace.save(tmp_path / "c.npz", compact=True)
    back = Trace.load(tmp_path / "c.npz")
    assert (back.status, back.reason, back.wall_s) == (sine_trace.status, sine_trace.reason, sine_trace.wall_s)
    assert np.array_equal(back.t, sine_trace.t)  # exact: instants are found by time
    for name, a in sine_trace.arrays.items():
        if name != "t":
            # exactly the float32 rounding of each value: a relative 6e-8, no other loss
            assert np.array_equal(back.arrays[name], a.astype(np.float32).astype(float)), name
    with np.load(tmp_path / "c.npz") as z:
        assert str(z["format"]) == COMPACT_FORMAT


def test_compact_trace_of_a_15_s_episode_is_under_1_mb_and_full_is_exact(sine_trace: Trace, tmp_path) -> None:
    sine_trace.save(tmp_path / "c.npz", compact=True)
    sine_trace.save(tmp_path / "f.npz")
    assert (tmp_path / "c.npz").stat().st_size <= 1_000_000
    assert (tmp_path / "f.npz").stat().st_size > 4 * (tmp_path / "c.npz").stat().st_size
    full = Trace.load(tmp_path / "f.npz")
    assert all(np.array_equal(full.arrays[k], v) for k, v in sine_trace.arrays.items())
    with np.load(tmp_path / "f.npz") as z:  # the full layout stays plain numpy
        assert z["q"].dtype == np.float64 and np.array_equal(z["q"], sine_trace.q)


def test_compact_encoding_inverts_any_bits_and_saturated_differences() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((500, 3)) * 10.0 ** rng.integers(-30, 30, (500, 3))
    a[7, 1], a[9, 2], a[11, 0] = np.nan, np.inf, -np.inf
    back = decode_column(encode_column(a), 3)
    assert np.array_equal(back, a.astype(np.float32).astype(float), equal_nan=True)
    b = a.copy()
    b[100:110] *= 0.5  # a limit acting over a few steps: tau_applied differs from tau there
    bits_a = decode_column(encode_column(a), 3, bits=True)
    back_b = decode_column(encode_column(b, base=a), 3, bits_a)
    assert np.array_equal(back_b, b.astype(np.float32).astype(float), equal_nan=True)
    t = np.arange(15_000) * 1e-3
    assert np.array_equal(decode_column(encode_column(t, np.float64), None), t)


def test_compact_trace_refuses_a_malformed_member(sine_trace: Trace, tmp_path) -> None:
    short = sine_trace.truncated(50)
    short.save(tmp_path / "c.npz", compact=True)
    with np.load(tmp_path / "c.npz") as z:
        members = {k: z[k] for k in z.files}
    bad = dict(members, e1=members["e1"][:, :-5])  # one step short
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(TraceError, match="'e1'"):
        Trace.load(tmp_path / "bad.npz")
    bad = dict(members, q=members["q"].astype(np.float32))
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(TraceError, match="'q'"):
        Trace.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad.npz", **{k: v for k, v in members.items() if k != "cond"})
    with pytest.raises(TraceError, match="'cond' is missing"):
        Trace.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad.npz", **dict(members, format=np.array("workbench-trace-compact-99")))
    with pytest.raises(TraceError, match="unknown trace format"):
        Trace.load(tmp_path / "bad.npz")
    assert set(COLUMNS) <= set(members)
