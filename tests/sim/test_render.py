"""Offscreen rendering (:mod:`workbench.sim.render`): frames, and one child that takes several jobs."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.scenario import Scenario
from workbench.sim.runner import Episode


# ------------------------------------------------------------------------------ frames and the viewer
def test_render_frames_offscreen(tmp_path) -> None:
    from workbench.plant.model import Q2
    from workbench.references import Hold
    from workbench.sim.render import RenderJob, RenderUnavailable, render_job

    trace = Episode(Scenario(q2_0=0.4, duration_s=0.7)).run(Hold(), "hold")
    trace.save(tmp_path / "t.npz")
    job = RenderJob(trace=str(tmp_path / "t.npz"), times=[0.0, 0.6, 5.0], frames_out=str(tmp_path / "f.npz"),
                    width=160, height=120)
    try:
        backend = render_job(job, timeout_s=120)
    except RenderUnavailable as exc:
        pytest.skip(f"no offscreen GL backend here: {exc}")
    assert backend
    with np.load(tmp_path / "f.npz") as z:
        frames, present, q = z["frames"], z["present"], z["q"]
    assert frames.shape == (3, 120, 160, 3) and frames.dtype == np.uint8
    assert list(present) == [True, True, False]  # the episode ends before t = 5 s
    assert frames[0].std() > 5  # a picture, not a blank
    assert q[0][Q2] == pytest.approx(0.4, abs=1e-9)
    # the platform swung between the two instants, so the pictures differ
    assert abs(q[1][Q2] - q[0][Q2]) > 0.05 and np.abs(frames[0].astype(int) - frames[1]).mean() > 0.5


# ------------------------------------------------------------------------------ frames: several jobs in one child
def test_one_render_child_takes_several_jobs_and_a_failing_one_does_not_stop_the_others(sine_trace, tmp_path) -> None:
    from workbench.sim import render as rendermod

    sine_trace.save(tmp_path / "t.npz", compact=True)
    jobs = [rendermod.RenderJob(trace=str(tmp_path / name), times=[0.0, 1.0], width=64, height=48)
            for name in ("t.npz", "missing.npz", "t.npz")]
    for backend in rendermod.candidate_backends():
        with rendermod.worker(backend) as child:
            if child.ready() is not None:  # no GL context with this backend
                continue
            a, bad, b = (child.run(job, 120) for job in jobs)
        break
    else:
        pytest.skip("no offscreen GL backend here")
    assert a.finished and b.finished and not bad.finished and "missing.npz" in bad.detail
    assert a.pid == bad.pid == b.pid  # one child for all three
    assert a.value["frames"].shape == (2, 48, 64, 3) and a.value["frames"].std() > 5
    assert np.array_equal(a.value["frames"], b.value["frames"])  # the same scene, reused, draws the same
