"""A SAC policy's deterministic action in numpy, read from its SB3 archive without importing torch.

Running a trained policy needs only its actor: SB3's ``MlpPolicy`` for SAC maps the float32
observation through ReLU layers (``actor.latent_pi.0``, ``.2``, ...) to the mean ``actor.mu`` of
a squashed Gaussian, whose mode ``tanh(mu)`` is the deterministic action, rescaled from
``[-1, 1]`` to the action box (``BasePolicy.unscale_action``).  :class:`Actor` evaluates exactly
that in float32, as torch does; the sums run in another order (numpy's BLAS, not torch's), so
actions agree with ``model.predict(obs, deterministic=True)`` to float32 rounding (a few 1e-7),
not bit for bit.  Training evaluates its candidates with the same :class:`Actor`
(:func:`baselines.sac.training.evaluate`), so a policy does in an episode exactly what it did in
the evaluation that selected it.

Why: importing torch and stable-baselines3 and constructing the model is a large start-up cost,
which every comparison worker would pay before its first SAC episode.  Policies this module cannot
represent (another activation, gSDE, a custom feature extractor) are run through SB3 instead
(:class:`SB3Actor`), a little slower to start.

The weights are read from the archive's ``policy.pth`` (torch's zip serialisation: a pickle of
the state dict whose tensors point at raw little-endian storages ``data/<key>``) with an
unpickler that builds arrays and nothing else: no code from the file runs.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: torch's storage classes as numpy dtypes (those a policy's state dict may use)
_STORAGE_DTYPES = {"FloatStorage": np.float32, "DoubleStorage": np.float64, "HalfStorage": np.float16,
                   "LongStorage": np.int64, "IntStorage": np.int32, "BoolStorage": np.bool_,
                   "ByteStorage": np.uint8}
#: SB3 policy_kwargs the numpy actor reproduces (any other value: :class:`SB3Actor`)
_PLAIN_KWARGS = {"net_arch", "use_sde", "n_critics", "share_features_extractor", "log_std_init"}


class ArchiveError(ValueError):
    """The archive is not an SB3 SAC policy this module can read (the caller names the file)."""


# ---------------------------------------------------------------------- torch's zip format, read with numpy
def _rebuild_tensor(storage: np.ndarray, offset: int, size: tuple[int, ...], stride: tuple[int, ...],
                    *_: Any) -> np.ndarray:
    """``torch._utils._rebuild_tensor_v2``: a view of ``storage`` (in elements), copied out."""
    item = storage.itemsize
    if len(size) != len(stride) or offset < 0:
        raise ArchiveError(f"a tensor of size {size} and stride {stride}")
    span = 1 + sum((n - 1) * s for n, s in zip(size, stride, strict=True)) if all(size) else 0
    if offset + span > storage.size:
        raise ArchiveError(f"a tensor of size {size} beyond its storage of {storage.size} elements")
    view = np.lib.stride_tricks.as_strided(storage[offset:], shape=size, strides=[s * item for s in stride])
    return np.array(view)


def _rebuild_parameter(data: np.ndarray, *_: Any) -> np.ndarray:
    return data


class _StateDictUnpickler(pickle.Unpickler):
    """Unpickles a torch state dict into numpy arrays; refuses every other global."""

    def __init__(self, file: io.BytesIO, storages: Mapping[str, bytes]) -> None:
        super().__init__(file)
        self.storages = storages

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("collections", "OrderedDict"):
            return OrderedDict
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "torch._utils" and name == "_rebuild_parameter":
            return _rebuild_parameter
        if module == "torch" and name in _STORAGE_DTYPES:
            return np.dtype(_STORAGE_DTYPES[name])
        raise ArchiveError(f"the state dict refers to {module}.{name}")

    def persistent_load(self, pid: Any) -> np.ndarray:
        if not (isinstance(pid, tuple) and len(pid) >= 5 and pid[0] == "storage" and isinstance(pid[1], np.dtype)):
            raise ArchiveError(f"an unknown storage record {str(pid)[:60]}")
        dtype, key, numel = pid[1], str(pid[2]), int(pid[4])
        raw = self.storages.get(key)
        if raw is None or len(raw) < numel * dtype.itemsize:
            raise ArchiveError(f"storage {key} is missing or short")
        return np.frombuffer(raw, dtype=dtype.newbyteorder("<"), count=numel)


def read_state_dict(pth: bytes) -> dict[str, np.ndarray]:
    """The tensors of a torch ``state_dict`` saved with ``torch.save`` (zip format), as numpy arrays."""
    try:
        with zipfile.ZipFile(io.BytesIO(pth)) as zf:
            names = zf.namelist()
            pkl = [n for n in names if n.endswith("/data.pkl")]
            if len(pkl) != 1:
                raise ArchiveError("policy.pth is not a torch zip archive (no data.pkl)")
            prefix = pkl[0][: -len("data.pkl")]
            order = zf.read(prefix + "byteorder").decode().strip() if prefix + "byteorder" in names else "little"
            if order != "little":
                raise ArchiveError(f"policy.pth stores {order}-endian tensors")
            storages = {n[len(prefix) + 5:]: zf.read(n) for n in names if n.startswith(prefix + "data/")}
            state = _StateDictUnpickler(io.BytesIO(zf.read(pkl[0])), storages).load()
    except (zipfile.BadZipFile, pickle.UnpicklingError, EOFError, KeyError, TypeError) as exc:
        raise ArchiveError(f"policy.pth cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, Mapping) or not all(isinstance(v, np.ndarray) for v in state.values()):
        raise ArchiveError("policy.pth is not a state dict of tensors")
    return {str(k): v for k, v in state.items()}


# ---------------------------------------------------------------------- the actor
@dataclass(frozen=True)
class Actor:
    """``a = unscale(tanh(mu(relu(... relu(W_1 obs + b_1)))))`` in float32: SB3's deterministic SAC action.

    ``hidden``: the ReLU layers' ``(W, b)``; ``mu``: the output layer's; ``low``/``high``: the
    action box.  Call it with one observation (``(n_obs,)``) or a batch (``(k, n_obs)``).
    """

    hidden: tuple[tuple[np.ndarray, np.ndarray], ...]
    mu: tuple[np.ndarray, np.ndarray]
    low: np.ndarray
    high: np.ndarray

    @property
    def n_obs(self) -> int:
        return int((self.hidden[0] if self.hidden else self.mu)[0].shape[1])

    @property
    def n_act(self) -> int:
        return int(self.mu[0].shape[0])

    def finite(self) -> list[str]:
        """The names of the layers holding a non-finite weight (empty: all finite)."""
        layers = [(f"actor.latent_pi.{2 * i}", wb) for i, wb in enumerate(self.hidden)] + [("actor.mu", self.mu)]
        return [name for name, (w, b) in layers if not (np.isfinite(w).all() and np.isfinite(b).all())]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        h = np.asarray(obs, dtype=np.float32)
        for w, b in self.hidden:
            h = np.maximum(h @ w.T + b, np.float32(0.0))  # nn.Linear, nn.ReLU
        a = np.tanh(h @ self.mu[0].T + self.mu[1])  # the squashed Gaussian's mode
        return self.low + np.float32(0.5) * (a + np.float32(1.0)) * (self.high - self.low)  # unscale_action

    @classmethod
    def from_state_dict(cls, state: Mapping[str, np.ndarray], low: np.ndarray, high: np.ndarray) -> Actor:
        """From an SB3 SAC policy's state dict (keys ``actor.latent_pi.<i>.weight``, ``actor.mu.weight``, ...)."""
        idx = sorted(int(k.split(".")[2]) for k in state if k.startswith("actor.latent_pi.") and k.endswith(".weight"))
        if "actor.mu.weight" not in state or "actor.mu.bias" not in state:
            raise ArchiveError("the state dict holds no actor.mu layer")
        if idx != list(range(0, 2 * len(idx), 2)):
            raise ArchiveError(f"actor.latent_pi layers {idx}: expected Linear layers at 0, 2, 4, ... with ReLUs")

        def layer(prefix: str) -> tuple[np.ndarray, np.ndarray]:
            w, b = state[f"{prefix}.weight"], state.get(f"{prefix}.bias")
            if b is None or w.ndim != 2 or b.shape != (w.shape[0],):
                raise ArchiveError(f"{prefix}: not a Linear layer")
            return np.ascontiguousarray(w, dtype=np.float32), np.ascontiguousarray(b, dtype=np.float32)

        hidden = tuple(layer(f"actor.latent_pi.{i}") for i in idx)
        mu = layer("actor.mu")
        for (w, _), (w_next, _) in zip(hidden, [*hidden[1:], mu], strict=True):
            if w_next.shape[1] != w.shape[0]:
                raise ArchiveError(f"layer sizes {w.shape} then {w_next.shape} do not chain")
        return cls(hidden, mu, np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32))


class SB3Actor:
    """The same interface over SB3's ``predict``: for policies :class:`Actor` does not represent."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.n_obs = int(np.prod(model.observation_space.shape or ()))
        self.n_act = int(np.prod(model.action_space.shape or ()))

    def finite(self) -> list[str]:
        import torch

        return [n for n, p in self.model.policy.named_parameters() if not bool(torch.isfinite(p).all())]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]


def _box(space: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
    """An SB3 ``data`` entry of a gymnasium Box as ``(low, high)`` float32 (from its printed arrays)."""
    try:
        low, high = (np.array(str(space[k]).strip("[]").split(), dtype=np.float32) for k in ("low", "high"))
    except (KeyError, TypeError, ValueError):
        raise ArchiveError(f"its {what} is not a readable Box") from None
    if low.shape != high.shape or not (np.isfinite(low).all() and np.isfinite(high).all() and (low < high).all()):
        raise ArchiveError(f"its {what} bounds {low} .. {high} are not a finite box")
    return low, high


def _is_sac_policy(entry: Any) -> bool:
    """Whether SB3's ``data["policy_class"]`` is its SAC ``MlpPolicy`` (``SACPolicy``), not a subclass of it."""
    if not isinstance(entry, dict) or entry.get("__module__") != "stable_baselines3.sac.policies":
        return False
    try:
        return b"SACPolicy" in base64.b64decode(str(entry.get(":serialized:", "")))
    except ValueError:
        return False


def numpy_actor(archive: zipfile.ZipFile) -> Actor | None:
    """The :class:`Actor` of an SB3 SAC archive, or ``None`` where it is not a plain MLP policy (use SB3)."""
    try:
        data = json.loads(archive.read("data"))
    except (KeyError, ValueError) as exc:
        raise ArchiveError(f"its data member is not SB3's JSON ({exc})") from None
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict) or set(kwargs) - _PLAIN_KWARGS or kwargs.get("use_sde") or data.get("use_sde"):
        return None
    if not _is_sac_policy(data.get("policy_class")):
        return None
    low, high = _box(data.get("action_space") or {}, "action space")
    return Actor.from_state_dict(read_state_dict(archive.read("policy.pth")), low, high)


__all__ = ["Actor", "ArchiveError", "SB3Actor", "numpy_actor", "read_state_dict"]
