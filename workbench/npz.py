"""A deflated ``.npz`` (ZIP) archive written in memory, with zlib-ng's deflate where it is installed.

``np.savez_compressed`` and :mod:`zipfile` deflate with the standard library's zlib.  zlib-ng
(the ``zlib-ng`` package) writes the same format -- a raw deflate stream any zlib inflates --
about twice as fast at the same level and to the same size (a comparison's compact trace: ~34
instead of ~63 ms at level 6, 0.974 MB either way).  :mod:`zipfile` has no way to be handed
another compressor or already-deflated data, so the archive is laid out here: for each member a
local header, its deflated bytes, and at the end the central directory (the ZIP format's
"APPNOTE" 4.3; no ZIP64, so members and the archive stay below 4 GiB -- larger ones go through
:mod:`zipfile`).  :func:`numpy.load` and :mod:`zipfile` read it like any other.
"""

from __future__ import annotations

import io
import struct
import time
import zipfile
import zlib
from collections.abc import Iterable

import numpy as np

try:  # the faster deflate; the standard library's otherwise (the same stream format)
    from zlib_ng import zlib_ng as _deflate
except ImportError:  # pragma: no cover - zlib-ng is a dependency; a missing wheel is slower, not wrong
    _deflate = zlib

_LOCAL = struct.Struct("<IHHHHHIIIHH")
_CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")
_END = struct.Struct("<IHHHHIIH")
_LIMIT = 0xFFFFFFFF  # beyond: ZIP64 (not written here)
_VERSION = 20  # "2.0": deflate
_MADE_BY = (3 << 8) | _VERSION  # Unix, as zipfile writes on Linux
_DEFLATED = 8


def npy_bytes(a: np.ndarray) -> bytes:
    """``a`` in the ``.npy`` format (what each member of an ``.npz`` holds)."""
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asanyarray(a), allow_pickle=False)
    return buf.getvalue()


def _dos_time(t: float) -> tuple[int, int]:
    y, mo, d, h, mi, s = time.localtime(t)[:6]
    return (h << 11) | (mi << 5) | (s // 2), ((max(y, 1980) - 1980) << 9) | (mo << 5) | d


def deflated_zip(members: Iterable[tuple[str, bytes]], level: int = 6) -> bytes:
    """A ZIP archive of ``members`` (name, bytes), each deflated at ``level``, as :func:`numpy.load` reads it."""
    members = list(members)
    if sum(len(data) for _, data in members) >= _LIMIT or len(members) >= 0xFFFF:
        return _zipfile(members, level)
    dtime, ddate = _dos_time(time.time())
    out = io.BytesIO()
    central = []
    for name, data in members:
        c = _deflate.compressobj(level, zlib.DEFLATED, -15)  # raw deflate, as ZIP stores it
        packed = c.compress(data) + c.flush()
        crc = zlib.crc32(data)
        raw = name.encode()
        offset = out.tell()
        out.write(_LOCAL.pack(0x04034B50, _VERSION, 0, _DEFLATED, dtime, ddate, crc, len(packed), len(data), len(raw),
                              0))
        out.write(raw)
        out.write(packed)
        central.append(_CENTRAL.pack(0x02014B50, _MADE_BY, _VERSION, 0, _DEFLATED, dtime, ddate, crc, len(packed),
                                     len(data), len(raw), 0, 0, 0, 0, 0o600 << 16, offset) + raw)
    start = out.tell()
    if start >= _LIMIT:
        return _zipfile(members, level)
    directory = b"".join(central)
    out.write(directory)
    out.write(_END.pack(0x06054B50, 0, 0, len(central), len(central), len(directory), start, 0))
    return out.getvalue()


def _zipfile(members: list[tuple[str, bytes]], level: int) -> bytes:
    """The same archive by :mod:`zipfile` (ZIP64 where needed; the standard library's deflate)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level, allowZip64=True) as zf:
        for name, data in members:
            with zf.open(name, "w", force_zip64=True) as fh:
                fh.write(data)
    return buf.getvalue()


__all__ = ["deflated_zip", "npy_bytes"]
