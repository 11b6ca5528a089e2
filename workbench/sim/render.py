"""Offscreen MuJoCo frames of a trace: the report's filmstrip and ``--video`` MP4s.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported,
so frames are rendered in a child process started with the backend set:
``python -m workbench.sim.render JOB.json`` (``MUJOCO_GL`` in its environment).  On a CPU-only
Linux machine ``egl`` (Mesa's ``libEGL``) and ``osmesa`` (Debian package ``libosmesa6``) both
work; :func:`candidate_backends` lists the ones to try, the user's ``MUJOCO_GL`` first.

A render job (JSON) names a trace (``.npz`` from :meth:`workbench.sim.trace.Trace.save`), the
times of the still frames and where they go (``.npz``: ``times``, ``frames``, ``present``),
and optionally an MP4.  The child exits with :data:`EXIT_NO_GL` and one line on stderr when
no GL context can be made, so the caller can try the next backend.  One child may take several
jobs (``python -m workbench.sim.render JOB.json ...``: one interpreter, one GL context and one
scene per frame size for all of them); a job that fails leaves its one-line reason in
:func:`error_path` and the others go on.  A child may also be started before its jobs exist
and take them as they come (:func:`serve`; the comparison's :mod:`workbench.compare.rendering`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: backends that render without a display on Linux, in the order they are tried
BACKENDS = ("egl", "osmesa")
#: exit code of the render child when no OpenGL context could be created
EXIT_NO_GL = 3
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

    def write(self, path: Path) -> None:
        path.write_text(json.dumps(asdict(self)))

    @classmethod
    def read(cls, path: Path) -> RenderJob:
        return cls(**json.loads(Path(path).read_text()))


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


def start(job_path: Path | Sequence[Path], backend: str) -> subprocess.Popen:
    """Start the render child for ``job_path`` (or several jobs, in one child) with ``MUJOCO_GL=backend``."""
    paths = [job_path] if isinstance(job_path, (str, Path)) else list(job_path)
    return subprocess.Popen([sys.executable, "-m", "workbench.sim.render", *map(str, paths)], env=_env(backend),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def serve(backend: str, stderr: Any) -> subprocess.Popen:
    """Start a serving render child (:data:`SERVE`) with ``MUJOCO_GL=backend``; its stderr goes to ``stderr``
    (a file: a pipe nobody reads until the end could fill)."""
    return subprocess.Popen([sys.executable, "-m", "workbench.sim.render", SERVE], env=_env(backend),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr, text=True, bufsize=1)


def error_path(job_path: str | Path) -> Path:
    """Where a child that ran several jobs leaves the one-line reason of one that failed."""
    return Path(job_path).with_suffix(".error")


def last_line(text: str | None) -> str:
    """The last non-empty line of a child's stderr (its one-line reason)."""
    lines = [ln.strip() for ln in (text or "").splitlines() if ln.strip()]
    return lines[-1] if lines else "no message"


def render_job(job: RenderJob, backends: Sequence[str] | None = None, timeout_s: float = 300.0) -> str:
    """Run ``job`` in a child, trying each backend in turn; return the one that worked.

    Raises :class:`RenderUnavailable` with every backend's reason when none could render.
    """
    import tempfile

    reasons = []
    with tempfile.TemporaryDirectory() as tmp:
        job_path = Path(tmp) / "job.json"
        job.write(job_path)
        for backend in backends or candidate_backends():
            proc = start(job_path, backend)
            try:
                _, err = proc.communicate(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                reasons.append(f"{backend}: timed out after {timeout_s:.0f} s")
                continue
            if proc.returncode == 0:
                return backend
            reasons.append(f"{backend}: {last_line(err)}")
    raise RenderUnavailable("; ".join(reasons))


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


def _stills(job: RenderJob, t: np.ndarray, q: np.ndarray, scenes: _Scenes | None = None) -> None:
    from workbench.io import atomic_write_bytes

    idx = frame_indices(t, job.times)
    frames = np.zeros((len(idx), job.height, job.width, 3), np.uint8)
    present = np.array([i is not None for i in idx])
    if any(present):
        own = scenes is None
        scenes = scenes or _Scenes()
        try:
            scene = scenes.get(job.model, job.width, job.height, job.camera)
            for j, i in enumerate(idx):
                if i is not None:
                    frames[j] = scene.frame(q[i])
        finally:
            if own:
                scenes.close()
    import io as _io

    buf = _io.BytesIO()
    # uncompressed: a scratch file the comparison reads back at once (compressing it cost 0.16 s a run)
    np.savez(buf, times=np.asarray(job.times, float), frames=frames, present=present,
                        q=np.array([q[i] if i is not None else np.full(q.shape[1], np.nan) for i in idx]))
    atomic_write_bytes(Path(job.frames_out), buf.getvalue())  # type: ignore[arg-type]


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


#: ``python -m workbench.sim.render -``: the jobs' paths come on stdin, one a line, until it closes
SERVE = "-"
#: what a serving child writes on stdout: once it can render, then after each job (its path follows);
#: and the line on its stdin that ends it (as EOF does)
READY, DONE, END = "ready", "done", "end"


def _job_paths(argv: list[str]) -> Any:
    """The job paths of ``argv``, or, serving (``argv == [SERVE]``), each line of stdin as it comes."""
    if argv != [SERVE]:
        yield from argv
        return
    for line in sys.stdin:
        if line.strip() == END:
            return
        if line.strip():
            yield line.strip()


def child_main(argv: list[str]) -> int:
    """Entry of ``python -m workbench.sim.render JOB.json [JOB.json ...]``, or ``... -`` (serving).

    One job: exit code 0, or 1 with its one-line reason on stderr.  Several: each in turn, a
    failure's reason written to its :func:`error_path` (and the last one on stderr, exit code 1).
    Either way :data:`EXIT_NO_GL` when no GL context can be made (nothing was rendered).

    Serving (:data:`SERVE`): the child starts before there is anything to render -- the imports,
    the GL context and the default scene with its first frame, about a second, done while the
    episodes run -- writes :data:`READY` on stdout, then takes the job paths from stdin as they
    come, writing ``done PATH`` after each (a failure's reason in its :func:`error_path`), and
    exits at the line :data:`END` (or when stdin closes).
    """
    if not argv:
        sys.stderr.write("usage: python -m workbench.sim.render JOB.json [JOB.json ...] | -\n")
        return 2
    serving = argv == [SERVE]
    jobs = {} if serving else {a: RenderJob.read(Path(a)) for a in argv}
    scenes = _Scenes()
    try:
        import mujoco

        if serving:  # the probe is the default scene and its first frame (shaders, buffers), made before any job
            default = RenderJob(trace="")
            scene = scenes.get(default.model, default.width, default.height, default.camera)
            scene.frame(scene.model.qpos0)
        else:
            probe = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
            mujoco.Renderer(probe, 8, 8).close()
    except Exception as exc:  # any GL failure: say which and let the caller try another backend
        scenes.close()
        backend = os.environ.get("MUJOCO_GL", "")
        msg = " ".join(str(exc).split()) or type(exc).__name__
        sys.stderr.write(f"MUJOCO_GL={backend}: {type(exc).__name__}: {msg}\n")
        return EXIT_NO_GL
    from workbench.sim.trace import Trace  # (imports mujoco: after the backend's probe above)

    failed = None
    try:
        if serving:
            print(READY, flush=True)
        for path in _job_paths(argv):
            try:
                job = jobs[path] if path in jobs else RenderJob.read(Path(path))
                tr = Trace.load(job.trace)  # either layout (a compact trace's columns are encoded)
                t, q = tr.t, tr.q
                if job.frames_out:
                    _stills(job, t, q, scenes)
                if job.video_out:
                    _video(job, t, q)
            except Exception as exc:  # one line for the report
                failed = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
                if serving or len(jobs) > 1:
                    error_path(path).write_text(failed + "\n")
            if serving:
                print(f"{DONE} {path}", flush=True)
    finally:
        scenes.close()
    if failed is not None:
        sys.stderr.write(failed + "\n")
        return 1
    return 0


def describe_backend(backend: str) -> str:
    """Human-readable name of a backend for the report."""
    return {"egl": "EGL (Mesa libEGL, no display)", "osmesa": "OSMesa (Debian package libosmesa6)",
            "glfw": "GLFW (a display)"}.get(backend, backend)




if __name__ == "__main__":  # pragma: no cover - the child process
    raise SystemExit(child_main(sys.argv[1:]))
