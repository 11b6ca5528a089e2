"""The SAC policy set: ``policy.zip``, ``metadata.json``, ``reward_curve.csv``, ``eval.csv`` in one folder.

The four files describe one policy (its call rate is in the metadata, its score in the metadata
and ``eval.csv``), so they are written and replaced as one: :func:`install_set` writes them into
a staging folder beside the output folder and swaps the two folders in one ``renameat2``
``RENAME_EXCHANGE`` call (Linux); a reader sees the old set or the new one, never a mixture and
never no folder.  Where that call is missing it falls back to two renames with the signals held,
and :func:`recover` puts the previous set back if a crash fell between them.  A set records the
SHA-256 of its policy, so a policy that is not the one its metadata describes is refused on load
(:func:`load_policy`), as are truncated, corrupt or foreign files.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import hashlib
import io
import json
import math
import os
import shutil
import signal
import tempfile
import threading
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from baselines._archive import zip_defect
from baselines.sac.actor import Actor, SB3Actor, numpy_actor
from workbench.errors import ReferenceProtocolError, UsageError
from workbench.io import write_synced
from workbench.lock import LOCK_FILE

#: the files of a set, in the order they are listed
SET_FILES = ("policy.zip", "metadata.json", "reward_curve.csv", "eval.csv")
#: what an SB3 SAC archive holds at least
SB3_MEMBERS = ("data", "policy.pth")
#: the agent rates a policy may declare [Hz] (the controller runs at 1 kHz)
RATE_RANGE = (0.5, 1000.0)


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------------- reading a set
def read_metadata(path: Path) -> dict[str, Any]:
    """``metadata.json`` as a dict; unreadable, not JSON or not an object raises a one-line UsageError."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ReferenceProtocolError(f"{str(path)!r}: unreadable ({_one_line(exc)})") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ReferenceProtocolError(f"{str(path)!r}: not valid JSON ({_one_line(exc)})") from None
    if not isinstance(data, dict):
        raise ReferenceProtocolError(f"{str(path)!r}: expected a JSON object, found {type(data).__name__}")
    return data


def recorded_rate(meta: Mapping[str, Any], meta_path: Path) -> float | None:
    """The agent rate a set's metadata declares (``config.agent_rate_hz``), checked; ``None`` if absent."""
    config = meta.get("config")
    if config is None:
        return None
    if not isinstance(config, dict):
        raise ReferenceProtocolError(f"{str(meta_path)!r}: 'config' is not an object")
    if "agent_rate_hz" not in config:
        return None
    rate = config["agent_rate_hz"]
    lo, hi = RATE_RANGE
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and lo <= rate <= hi):
        raise ReferenceProtocolError(f"{str(meta_path)!r}: config.agent_rate_hz = {rate!r}: expected a rate in "
                                     f"[{lo:g}, {hi:g}] Hz")
    return float(rate)


def recorded_score(meta: Mapping[str, Any]) -> float | None:
    """The evaluation score that selected a set's policy (``policy.best.score``), if it records one."""
    best = (meta.get("policy") or {}).get("best") if isinstance(meta.get("policy"), dict) else None
    score = best.get("score") if isinstance(best, dict) else None
    if isinstance(score, bool) or not isinstance(score, (int, float)) or math.isnan(score):
        return None
    return float(score)


def incomparable(meta: Mapping[str, Any], eval_q2_0: list[float], env_config: Mapping[str, Any]) -> str | None:
    """Why a set's recorded score cannot be ranked against this run's evaluation (``None``: it can).

    The score is the worst peak |q2| over the evaluation angles on the nominal plant, minus 1
    if task 1 missed its goals; it compares when the angles, the evaluation scenario (horizon,
    mode, bounds, limits; not the initial angle or seed) and the plant (its swing frequency)
    are the same.  The reward, the agent rate and the networks may differ: they make the
    policy, not the test.
    """
    config, env = meta.get("config"), meta.get("env")
    if not isinstance(config, dict) or not isinstance(env, dict) or not isinstance(env.get("scenario"), dict):
        return "its metadata.json records no training configuration"
    old_angles = config.get("eval_q2_0")
    if not isinstance(old_angles, list) or sorted(map(float, old_angles)) != sorted(map(float, eval_q2_0)):
        return f"it was evaluated from q2_0 = {old_angles}, this run evaluates from {list(eval_q2_0)}"
    new_sc = env_config["scenario"]
    for key, value in new_sc.items():
        if key in ("q2_0", "seed"):
            continue
        if env["scenario"].get(key) != value:
            return f"its evaluation scenario has {key} = {env['scenario'].get(key)!r}, this run's {value!r}"
    old_w, new_w = env.get("swing_omega_rad_s"), env_config.get("swing_omega_rad_s")
    if not isinstance(old_w, (int, float)) or abs(old_w - new_w) > 1e-6 * abs(new_w):
        return f"it was trained on another plant (swing frequency {old_w!r} rad/s, this plant's {new_w:.6g})"
    return None


def load_policy(path: str | os.PathLike, rate_hz: float | None = None) -> tuple[Actor | SB3Actor, dict[str, Any],
                                                                               float | None]:
    """Load and check a SAC policy and the ``metadata.json`` beside it: ``(actor, metadata, recorded rate)``.

    The actor is the policy's deterministic action: read into numpy without torch
    (:class:`~baselines.sac.actor.Actor`) where the policy is SB3's plain MLP, else run by SB3.

    Refused with a one-line :class:`ReferenceProtocolError` naming the file: a missing, truncated
    or corrupt archive, one that is not an SB3 policy, one made for another observation or
    action space, non-finite weights, a metadata file that is not a JSON object or declares a
    bad rate, or a policy whose SHA-256 is not the one its metadata records.
    """
    from workbench.plant.model import NV

    path = Path(path)
    where = f"SAC policy {str(path)!r}"
    if not path.is_file():
        raise ReferenceProtocolError(f"{where} does not exist (train one with `workbench train sac`)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ReferenceProtocolError(f"{where}: unreadable ({_one_line(exc)})") from None
    defect = zip_defect(data)
    if defect is not None:
        raise ReferenceProtocolError(f"{where}: not a complete zip archive ({defect})")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            names = set(zf.namelist())
            broken = zf.testzip()  # reads every member and checks its CRC
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError) as exc:
        raise ReferenceProtocolError(f"{where}: not a complete zip archive (truncated or corrupt: "
                                     f"{_one_line(exc)})") from None
    if broken is not None:
        raise ReferenceProtocolError(f"{where}: corrupt archive (member {broken!r} fails its CRC check)")
    missing = [m for m in SB3_MEMBERS if m not in names]
    if missing:
        raise ReferenceProtocolError(f"{where}: not a stable-baselines3 policy (no {', '.join(missing)} in the "
                                     "archive)")
    meta: dict[str, Any] = {}
    meta_path = path.with_name("metadata.json")
    declared = None
    if meta_path.exists():
        meta = read_metadata(meta_path)
        declared = recorded_rate(meta, meta_path)
        recorded = (meta.get("policy") or {}).get("sha256") if isinstance(meta.get("policy"), dict) else None
        if recorded is not None and recorded != sha256(data):
            raise ReferenceProtocolError(f"{where} does not match the {str(meta_path)!r} beside it (its sha256 "
                                         f"{sha256(data)[:12]}..., recorded {str(recorded)[:12]}...): policy and "
                                         "metadata are from different sets")
    if rate_hz is not None:
        lo, hi = RATE_RANGE
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not lo <= rate_hz <= hi:
            raise ReferenceProtocolError(f"rate_hz = {rate_hz!r}: expected a rate in [{lo:g}, {hi:g}] Hz")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            actor: Actor | SB3Actor | None = numpy_actor(zf)
        if actor is None:  # not a plain MLP policy: SB3 runs it
            from stable_baselines3 import SAC

            actor = SB3Actor(SAC.load(io.BytesIO(data), device="cpu",
                                      custom_objects={"buffer_size": 1, "learning_starts": 0}))
    except Exception as exc:  # SB3, torch and the reader raise many kinds on a bad archive: one line names it
        raise ReferenceProtocolError(f"{where}: cannot be loaded as a SAC policy ({type(exc).__name__}: "
                                     f"{_one_line(exc)})") from None
    obs_shape, act_shape = (actor.n_obs,), (actor.n_act,)
    if obs_shape != (2 * NV,) or act_shape != (2,):
        raise ReferenceProtocolError(f"{where}: made for observation shape {obs_shape} and action shape "
                                     f"{act_shape}; this plant's policies take observation ({2 * NV},) [q, qdot] "
                                     "and give action (2,) (q5_ref, q7_ref)")
    bad = actor.finite()
    if bad:
        raise ReferenceProtocolError(f"{where}: non-finite weights in {', '.join(bad[:3])}"
                                     f"{' ...' if len(bad) > 3 else ''}")
    return actor, meta, declared


# ---------------------------------------------------------------------- replacing a set
@contextmanager
def signals_held() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM for the duration (main thread only), then deliver them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def hold(signum: int, frame: Any) -> None:
        got.append(signum)

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in dict.fromkeys(got):
            signal.raise_signal(s)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2() -> Any:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def _exchange(a: Path, b: Path) -> None:
    """Swap two folders: atomically where the kernel can, else by two renames (see the module docstring)."""
    fn = _renameat2()
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
            raise OSError(err, os.strerror(err), str(b))
    backup = b.with_name(f".{b.name}.previous")
    os.rename(b, backup)
    try:
        os.rename(a, b)
    except BaseException:
        os.rename(backup, b)
        raise
    os.rename(backup, a)


def _link(src: Path, dst: Path) -> bool:
    """Hard-link ``src`` as ``dst`` (``False`` where the file system cannot: the caller copies)."""
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        return False
    return True


def _locked(path: Path) -> bool:
    """Whether another open file description holds a ``flock`` on ``path`` (:mod:`workbench.lock`'s lock)."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # (drops the probe's own lock)
    return False


def recover(out_dir: Path) -> bool:
    """Put back the previous set if a crash fell between the two renames of the fallback swap.

    Not while the run that is swapping holds the lock of the folder (its lock file travels with the
    previous set, see :func:`install_set`): that swap is in progress, not cut short.
    """
    backup = out_dir.with_name(f".{out_dir.name}.previous")
    if not out_dir.exists() and backup.is_dir() and not _locked(backup / LOCK_FILE):
        os.rename(backup, out_dir)
        return True
    return False


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def install_set(out_dir: str | os.PathLike, files: Mapping[str, bytes]) -> Path:
    """Replace the set in ``out_dir`` by ``files`` (name -> bytes), all together and atomically.

    Anything else the folder holds (a README, say) is carried over; ``out_dir`` is created if
    missing.  A failure or an interruption before the swap leaves the old set untouched.  The
    folder's lock file (:data:`workbench.lock.LOCK_FILE`) is carried over as a hard link, not a
    copy: the run holding the lock of ``out_dir`` (:class:`workbench.lock.FolderLock`) then holds
    it on the new folder as well, so the swap does not let a second run in.
    """
    out = Path(out_dir)
    real = out.resolve() if out.is_symlink() else out  # swap the folder a link points to, keep the link
    real.parent.mkdir(parents=True, exist_ok=True)
    if real.exists() and not real.is_dir():
        raise UsageError(f"--out {str(out)!r} is a file: expected a folder")
    staging = Path(tempfile.mkdtemp(prefix=f".{real.name}.staging-", dir=real.parent))
    try:
        for name, data in files.items():
            fd = os.open(staging / name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            try:
                write_synced(fd, data)
            finally:
                os.close(fd)
        if real.is_dir():
            for entry in real.iterdir():
                if entry.name in files:
                    continue
                if entry.name == LOCK_FILE and _link(entry, staging / entry.name):
                    continue  # the same file: whoever holds the folder's lock holds it in the new set too
                if entry.is_dir() and not entry.is_symlink():
                    shutil.copytree(entry, staging / entry.name, symlinks=True)
                else:
                    shutil.copy2(entry, staging / entry.name, follow_symlinks=False)
            os.chmod(staging, real.stat().st_mode & 0o7777)
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(staging, 0o777 & ~umask)
        _fsync_dir(staging)
        with signals_held():
            if real.exists():
                _exchange(staging, real)  # staging now holds the previous set
            else:
                os.rename(staging, real)
            _fsync_dir(real.parent)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


__all__ = ["SET_FILES", "load_policy", "read_metadata", "recorded_rate", "recorded_score", "incomparable",
           "install_set", "recover", "signals_held", "sha256"]
