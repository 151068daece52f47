"""A small writer of the published ULog file format (PX4), for the tests.

Written from the format's documentation, independently of pyulog (which the toolkit reads
with), so a round trip checks both sides. Layout (little endian):

* header: magic ``55 4C 6F 67 01 12 35``, version byte 1, uint64 start timestamp [us];
* definitions: each message is ``uint16 size, uint8 type, payload``:
  ``B`` flag bits (8 compat + 8 incompat bytes + 3 uint64 appended offsets),
  ``I`` info (uint8 key length, key ``"<type> <name>"``, value), ``F`` formats
  (``"name:type field;type field;..."``, the first field ``uint64_t timestamp``);
* data: ``A`` add-logged-message (uint8 multi_id, uint16 msg_id, topic name) and ``D`` data
  (uint16 msg_id, the fields packed without padding), in time order.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["ULogWriter"]

_MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"
_CODES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H",
          "int16_t": "h", "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d",
          "bool": "?"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


class ULogWriter:
    """Collect topics and samples, then :meth:`save` a ``.ulg`` file."""

    def __init__(self, start_us: int, sys_name: str = "PX4") -> None:
        self.start_us = int(start_us)
        self.sys_name = sys_name
        self._formats: dict[str, list[tuple[str, str]]] = {}
        self._subs: list[tuple[int, int, str]] = []  # (msg_id, multi_id, name)
        self._data: list[tuple[int, int, bytes]] = []  # (timestamp, msg_id, payload)

    def add_topic(self, name: str, fields: Sequence[tuple[str, str]], multi_id: int = 0
                  ) -> int:
        """Declare topic ``name`` with ``fields`` ``[(type, field), ...]`` (a type may be an
        array ``float[4]``; ``uint64_t timestamp`` is prepended); returns its msg_id."""
        full = [("uint64_t", "timestamp"), *fields]
        if name in self._formats and self._formats[name] != full:
            raise ValueError(f"topic {name!r} declared twice with different fields")
        self._formats[name] = full
        msg_id = len(self._subs)
        self._subs.append((msg_id, multi_id, name))
        return msg_id

    def write(self, msg_id: int, timestamp_us: int, values: Sequence[float | Sequence[float]]
              ) -> None:
        """One sample of topic ``msg_id``; ``values`` in the declared field order (after
        the timestamp), arrays as sequences."""
        name = self._subs[msg_id][2]
        payload = struct.pack("<Q", int(timestamp_us))
        for (typ, _), val in zip(self._formats[name][1:], values, strict=True):
            base, _, count = typ.partition("[")
            code = _CODES[base]
            if count:
                n = int(count.rstrip("]"))
                arr = np.asarray(val).reshape(n)
                payload += struct.pack("<" + code * n, *arr.tolist())
            else:
                payload += struct.pack("<" + code, val.item() if hasattr(val, "item") else val)
        self._data.append((int(timestamp_us), msg_id, struct.pack("<H", msg_id) + payload))

    def save(self, path: str | Path) -> None:
        out = bytearray(_MAGIC + bytes([1]) + struct.pack("<Q", self.start_us))
        out += _msg("B", bytes(16) + struct.pack("<QQQ", 0, 0, 0))
        key = f"char[{len(self.sys_name)}] sys_name".encode()
        out += _msg("I", bytes([len(key)]) + key + self.sys_name.encode())
        for name, fields in self._formats.items():
            text = name + ":" + "".join(f"{t} {f};" for t, f in fields)
            out += _msg("F", text.encode())
        for msg_id, multi_id, name in self._subs:
            out += _msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        for _, _, payload in sorted(self._data, key=lambda d: d[0]):
            out += _msg("D", payload)
        Path(path).write_bytes(bytes(out))
