"""Whether a zip archive (an SB3 policy, an ``.npz``) is complete: the shared check of the baselines' loaders.

:mod:`zipfile` alone is not enough: it finds the *last* end-of-archive record in a file, so an
archive cut short inside a nested zip (an SB3 ``policy.pth`` is one) opens as that inner
archive.  A complete archive ends with its own record, whose central directory ends where the
record begins.
"""

from __future__ import annotations

import struct

_EOCD = b"PK\x05\x06"
_EOCD_SIZE = 22


def zip_defect(data: bytes) -> str | None:
    """What is wrong with ``data`` as a whole zip archive (``None``: its end record closes it)."""
    tail_start = max(0, len(data) - (_EOCD_SIZE + 0xFFFF))
    pos = data.rfind(_EOCD, tail_start)
    while pos >= 0:
        record = data[pos:pos + _EOCD_SIZE]
        if len(record) == _EOCD_SIZE:
            _, disk, _, _, entries, cd_size, cd_offset, comment = struct.unpack("<4s4H2LH", record)
            if pos + _EOCD_SIZE + comment == len(data):
                if disk != 0:
                    return "a multi-part archive"
                if cd_offset == 0xFFFFFFFF:  # zip64: its own records carry the sizes; zipfile checks them
                    return None
                if cd_offset + cd_size != pos:
                    return "truncated or corrupt: its central directory does not end at its end record"
                return None
        pos = data.rfind(_EOCD, tail_start, pos)
    return "truncated or corrupt: no end-of-archive record at its end" if data else "empty"


__all__ = ["zip_defect"]
