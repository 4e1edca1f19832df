"""Protobuf messages decoded from the wire format with the schema a channel advertises (a
serialized ``google.protobuf.FileDescriptorSet``), written here to the published encoding spec
(protobuf.dev/programming-guides/encoding) so that a test checks the Foxglove-schema channels
without the protobuf library or foxglove-sdk.  Returns dicts by field name; repeated fields as
lists; nested messages as dicts; enums as ints."""
from __future__ import annotations

import struct
from typing import Any

# descriptor.proto field numbers
_FDS_FILE = 1
_FILE_PACKAGE, _FILE_MESSAGE = 2, 4
_MSG_NAME, _MSG_FIELD, _MSG_NESTED = 1, 2, 3
_FIELD_NAME, _FIELD_NUMBER, _FIELD_LABEL, _FIELD_TYPE, _FIELD_TYPE_NAME = 1, 3, 4, 5, 6
_LABEL_REPEATED = 3
# FieldDescriptorProto.Type
DOUBLE, FLOAT, INT64, UINT64, INT32, FIXED64, FIXED32, BOOL, STRING = 1, 2, 3, 4, 5, 6, 7, 8, 9
MESSAGE, BYTES, UINT32, ENUM, SFIXED32, SFIXED64, SINT32, SINT64 = 11, 12, 13, 14, 15, 16, 17, 18
_VARINT_TYPES = {INT64, UINT64, INT32, BOOL, UINT32, ENUM, SINT32, SINT64}


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, i
        shift += 7


def fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of every field in ``buf``."""
    out, i = [], 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _varint(buf, i)
        elif wt == 1:
            v, i = buf[i:i + 8], i + 8
        elif wt == 2:
            n, i = _varint(buf, i)
            v, i = buf[i:i + n], i + n
        elif wt == 5:
            v, i = buf[i:i + 4], i + 4
        else:
            raise ValueError(f'wire type {wt} (groups) not supported')
        out.append((num, wt, v))
    return out


def _scalar(ftype: int, wt: int, raw: Any) -> Any:
    if ftype == DOUBLE:
        return struct.unpack('<d', raw)[0]
    if ftype == FLOAT:
        return struct.unpack('<f', raw)[0]
    if ftype in (FIXED64, SFIXED64):
        return struct.unpack('<Q' if ftype == FIXED64 else '<q', raw)[0]
    if ftype in (FIXED32, SFIXED32):
        return struct.unpack('<I' if ftype == FIXED32 else '<i', raw)[0]
    if ftype == BOOL:
        return bool(raw)
    if ftype in (SINT32, SINT64):
        return (raw >> 1) ^ -(raw & 1)
    if ftype in (INT64, INT32) and raw >= 1 << 63:
        return raw - (1 << 64)
    if ftype == STRING:
        return bytes(raw).decode()
    return raw


def _packed(ftype: int, raw: bytes) -> list:
    if ftype in _VARINT_TYPES:
        vals, i = [], 0
        while i < len(raw):
            v, i = _varint(raw, i)
            vals.append(_scalar(ftype, 0, v))
        return vals
    size = 8 if ftype in (DOUBLE, FIXED64, SFIXED64) else 4
    return [_scalar(ftype, 1, raw[k:k + size]) for k in range(0, len(raw), size)]


class Descriptors:
    """Message types of a FileDescriptorSet by full name (``foxglove.SceneUpdate``)."""

    def __init__(self, fds: bytes) -> None:
        self.types: dict[str, dict[int, tuple[str, int, int, str]]] = {}
        for num, _, f in fields(fds):
            if num != _FDS_FILE:
                continue
            pkg = next((bytes(v).decode() for n, _, v in fields(f) if n == _FILE_PACKAGE), '')
            for n, _, m in fields(f):
                if n == _FILE_MESSAGE:
                    self._add(m, pkg)

    def _add(self, msg: bytes, scope: str) -> None:
        parts = fields(msg)
        name = next(bytes(v).decode() for n, _, v in parts if n == _MSG_NAME)
        full = f'{scope}.{name}' if scope else name
        table = {}
        for n, _, v in parts:
            if n == _MSG_FIELD:
                fd = {k: val for k, _, val in fields(v)}
                table[fd[_FIELD_NUMBER]] = (bytes(fd[_FIELD_NAME]).decode(), fd.get(_FIELD_LABEL, 1),
                                            fd[_FIELD_TYPE], bytes(fd.get(_FIELD_TYPE_NAME, b'')).decode().lstrip('.'))
            elif n == _MSG_NESTED:
                self._add(v, full)
        self.types[full] = table

    def decode(self, type_name: str, buf: bytes) -> dict:
        table, out = self.types[type_name], {}
        for num, wt, raw in fields(buf):
            if num not in table:
                continue
            name, label, ftype, tname = table[num]
            if ftype == MESSAGE:
                vals = [self.decode(tname, raw)]
            elif wt == 2 and ftype not in (STRING, BYTES):
                vals = _packed(ftype, raw)
            else:
                vals = [_scalar(ftype, wt, raw)]
            if label == _LABEL_REPEATED:
                out.setdefault(name, []).extend(vals)
            else:
                out[name] = vals[-1]
        return out
