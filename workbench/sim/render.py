"""Offscreen MuJoCo frames of a trace: the report's filmstrip and ``--video`` MP4s.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so
frames are rendered in a child started with the backend set: a render child
(:func:`worker`, a :class:`~workbench.worker.WorkerProcess` serving this module) makes its GL
context and default scene once (:func:`setup`), then renders one :class:`RenderJob` after
another (:func:`handle`): a trace (``.npz`` from :meth:`workbench.sim.trace.Trace.save`), the
times of its still frames (returned to the parent) and optionally an MP4.  On a CPU-only Linux
machine ``egl`` (Mesa's ``libEGL``) and ``osmesa`` (Debian package ``libosmesa6``) both work;
:func:`candidate_backends` lists the ones to try, the user's ``MUJOCO_GL`` first: a child that
cannot make a GL context fails its set-up, naming the backend, and the caller tries the next.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: backends that render without a display on Linux, in the order they are tried
BACKENDS = ("egl", "osmesa")
#: ``swing``: a free camera looking along +y (like the model's ``side`` camera) framed so the
#: suspension point and a swing of +-1 rad stay in view; any camera name in the MJCF also works
CAMERA = "swing"
SWING_VIEW = {"lookat": (0.0, 0.0, 1.55), "distance": 3.9, "azimuth": 90.0, "elevation": -4.0}


class RenderUnavailable(RuntimeError):
    """No offscreen GL backend could render (the message says what each one reported)."""


@dataclass
class RenderJob:
    """What one render child does: still frames of a trace and/or its MP4."""

    trace: str
    times: list[float] = field(default_factory=list)
    frames_out: str | None = None
    video_out: str | None = None
    width: int = 480
    height: int = 360
    video_width: int = 640
    video_height: int = 480
    fps: int = 30
    camera: str = CAMERA
    model: str | None = None


def candidate_backends() -> list[str]:
    """Backends to try: the user's ``MUJOCO_GL`` (if set) first, then ``egl`` and ``osmesa``."""
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    first = [user] if user and user not in ("disable", "disabled", "off", "false", "0") else []
    return first + [b for b in BACKENDS if b not in first]


def frame_indices(t: np.ndarray, times: Sequence[float], dt: float = 1e-3) -> list[int | None]:
    """Index of the sample at each time; ``None`` where the trace ends before it."""
    out: list[int | None] = []
    for time in times:
        if len(t) == 0 or time > t[-1] + 0.5 * dt:
            out.append(None)
        else:
            out.append(int(min(np.searchsorted(t, time - 0.5 * dt), len(t) - 1)))
    return out


def _env(backend: str) -> dict[str, str]:
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif backend == "egl":
        env.setdefault("PYOPENGL_PLATFORM", "egl")
    return env


#: the server module of a render child (:class:`~workbench.worker.WorkerProcess`)
SERVER = "workbench.sim.render"


def worker(backend: str, start_limit_s: float = 120.0) -> Any:
    """A render child (not started) with ``MUJOCO_GL=backend``: :func:`setup` makes its GL context, then it
    takes :class:`RenderJob` s (:func:`handle`).  Its output is discarded (a GL library's warnings)."""
    from workbench.worker import WorkerProcess

    return WorkerProcess(SERVER, env=_env(backend), start_limit_s=start_limit_s,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def render_job(job: RenderJob, backends: Sequence[str] | None = None, timeout_s: float = 300.0) -> str:
    """Run ``job`` in a render child, trying each backend in turn; return the one that worked.

    The stills go to ``job.frames_out`` (``.npz``: ``times``, ``frames``, ``present``, ``q``).  Raises
    :class:`RenderUnavailable` with every backend's reason when none could render.
    """
    reasons = []
    for backend in backends or candidate_backends():
        with worker(backend, start_limit_s=timeout_s) as child:
            out = child.run(job, timeout_s)
        if out.finished:
            if job.frames_out and out.value is not None:
                save_stills(job.frames_out, out.value)
            return backend
        reasons.append(f"{backend}: {out.detail}")
    raise RenderUnavailable("; ".join(reasons))


def save_stills(path: str | Path, stills: dict[str, np.ndarray]) -> None:
    """The stills of :func:`handle` as an ``.npz`` at ``path`` (atomically)."""
    import io

    from workbench.io import atomic_write_bytes

    buf = io.BytesIO()
    np.savez_compressed(buf, **stills)
    atomic_write_bytes(Path(path), buf.getvalue())


# ---------------------------------------------------------------------------- the child
def render_model(model_path: str | None = None) -> Any:
    """The plant's MjModel with a light gradient sky added (for pictures only; same ``qpos``)."""
    import mujoco

    from workbench.plant.model import default_model_path

    spec = mujoco.MjSpec.from_file(str(model_path or default_model_path()))
    spec.add_texture(name="workbench_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.95, 0.96, 0.98],
                     rgb2=[0.70, 0.76, 0.84], width=64, height=64)
    return spec.compile()


def make_camera(model: Any, camera: str = CAMERA) -> Any:
    """``camera`` as what ``Renderer.update_scene`` takes: a free camera for ``swing``, else a name."""
    import mujoco

    if camera != "swing":
        return camera
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = SWING_VIEW["lookat"]
    cam.distance = SWING_VIEW["distance"]
    cam.azimuth = SWING_VIEW["azimuth"]
    cam.elevation = SWING_VIEW["elevation"]
    return cam


class Scene:
    """A model, scratch data and one offscreen renderer (create inside the render child)."""

    def __init__(self, model_path: str | None, width: int, height: int, camera: str = CAMERA) -> None:
        import mujoco

        self.mujoco = mujoco
        self.model = render_model(model_path)
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        self.data = mujoco.MjData(self.model)
        self.camera = make_camera(self.model, camera)
        self.renderer = mujoco.Renderer(self.model, height, width)

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        """An RGB image (H, W, 3, uint8) of the plant at ``qpos``."""
        mj = self.mujoco
        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0.0
        mj.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


class _Scenes:
    """One :class:`Scene` per (model, size, camera), made on first use, closed together."""

    def __init__(self) -> None:
        self.scenes: dict[tuple, Scene] = {}

    def get(self, model: str | None, width: int, height: int, camera: str) -> Scene:
        key = (model, width, height, camera)
        if key not in self.scenes:
            self.scenes[key] = Scene(model, width, height, camera)
        return self.scenes[key]

    def close(self) -> None:
        for scene in self.scenes.values():
            scene.close()
        self.scenes.clear()


def _stills(job: RenderJob, t: np.ndarray, q: np.ndarray, scenes: _Scenes) -> dict[str, np.ndarray]:
    """The frames at ``job.times`` (``present``: where the trace reaches them) and the poses drawn."""
    idx = frame_indices(t, job.times)
    frames = np.zeros((len(idx), job.height, job.width, 3), np.uint8)
    present = np.array([i is not None for i in idx])
    if any(present):
        scene = scenes.get(job.model, job.width, job.height, job.camera)
        for j, i in enumerate(idx):
            if i is not None:
                frames[j] = scene.frame(q[i])
    return {"times": np.asarray(job.times, float), "frames": frames, "present": present,
            "q": np.array([q[i] if i is not None else np.full(q.shape[1], np.nan) for i in idx])}


def _video(job: RenderJob, t: np.ndarray, q: np.ndarray) -> None:
    """An MP4 of the whole trace at ``job.fps`` (imageio-ffmpeg's own ffmpeg), written then renamed."""
    import imageio.v2 as imageio

    if len(t) == 0:
        return
    out = Path(job.video_out)  # type: ignore[arg-type]
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.part.mp4")  # ffmpeg needs the .mp4 suffix
    times = np.arange(0.0, t[-1] + 1e-9, 1.0 / job.fps)
    scene = Scene(job.model, job.video_width, job.video_height, job.camera)
    try:
        writer = imageio.get_writer(str(tmp), format="FFMPEG", fps=job.fps, codec="libx264",
                                    pixelformat="yuv420p", macro_block_size=16, quality=7)
        try:
            for i in frame_indices(t, times):
                if i is not None:
                    writer.append_data(scene.frame(q[i]))
        finally:
            writer.close()
        os.replace(tmp, out)
    finally:
        scene.close()
        tmp.unlink(missing_ok=True)


_SCENES: _Scenes | None = None


def setup(payload: Any = None) -> None:
    """A render child's set-up: the GL context, the default scene and its first frame (shaders, buffers),
    made before any job.  Raises, naming ``MUJOCO_GL``, where no GL context can be made."""
    global _SCENES
    _SCENES = _Scenes()
    try:
        default = RenderJob(trace="")
        scene = _SCENES.get(default.model, default.width, default.height, default.camera)
        scene.frame(scene.model.qpos0)
    except Exception as exc:  # any GL failure: say which, and the caller tries another backend
        _SCENES.close()
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise RuntimeError(f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: {type(exc).__name__}: {msg}") from None


def handle(job: RenderJob) -> dict[str, np.ndarray] | None:
    """Render ``job``: its stills (:func:`_stills`, where it asks for any) and its MP4 (``video_out``)."""
    from workbench.sim.trace import Trace  # (imports mujoco: after the backend's set-up)

    assert _SCENES is not None
    tr = Trace.load(job.trace)  # either layout (a compact trace's columns are encoded)
    stills = _stills(job, tr.t, tr.q, _SCENES) if job.times else None
    if job.video_out:
        _video(job, tr.t, tr.q)
    return stills


def describe_backend(backend: str) -> str:
    """Human-readable name of a backend for the report."""
    return {"egl": "EGL (Mesa libEGL, no display)", "osmesa": "OSMesa (Debian package libosmesa6)",
            "glfw": "GLFW (a display)"}.get(backend, backend)




if __name__ == "__main__":  # pragma: no cover - the child: this module by its own name (its job class)
    from workbench.sim import render as _render
    from workbench.worker import serve

    serve(_render.setup, _render.handle)
