"""Metadata records and attachments in an MCAP file that rosbags writes, and their indexes.

rosbags' MCAP writer knows only its own ``rosbag2`` metadata record. This module writes MCAP
Metadata (op 0x0C) and Attachment (op 0x09) records into a file's data section and puts their
MetadataIndex / AttachmentIndex records into the summary (with the Statistics counts), so that an
indexed reader (``mcap``'s SeekingReader, ``mcap info``) finds them as well as a linear one.
Format: https://mcap.dev/spec (little-endian; strings and maps length-prefixed). No rclpy import.

Two ways in
    :func:`write_records` at the start of a bag (after the header, before any chunk: the records
    reach the disk with the first flush, so a killed writer's flushed part keeps them) and, once
    the writer has written its summary, :func:`index_records` adds their indexes to it in place.
    :func:`append_records` adds records to a finished file (e.g. metrics.json once the mission
    is analysed): it writes a complete new file beside it and replaces the original atomically,
    so the bag is readable whatever moment the process dies.
"""
from __future__ import annotations

import os
import struct
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterable, Mapping

MAGIC = b'\x89MCAP0\r\n'
OP_FOOTER, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x02, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
_FOOTER_LEN = 1 + 8 + 20          # opcode, length, (summary_start, summary_offset_start, summary_crc)
_DATA_END_LEN = 1 + 8 + 4


class McapError(Exception):
    """The file is not an MCAP file this module can extend (one line for the user)."""


@dataclass(frozen=True)
class Attachment:
    name: str
    data: bytes
    media_type: str
    log_time_ns: int = 0          # 0: the time of writing


@dataclass(frozen=True)
class Written:
    """A record written into the data section: where it is, and the body of its index record."""

    index_op: int
    offset: int
    length: int
    index_body: bytes


def _string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack('<I', len(raw)) + raw


def _record(op: int, body: bytes) -> bytes:
    return struct.pack('<BQ', op, len(body)) + body


def _metadata(name: str, values: Mapping[str, str]) -> tuple[bytes, bytes]:
    pairs = b''.join(_string(str(k)) + _string(str(v)) for k, v in sorted(values.items()))
    rec = _record(OP_METADATA, _string(name) + struct.pack('<I', len(pairs)) + pairs)
    return rec, _string(name)


def _attachment(att: Attachment) -> tuple[bytes, bytes]:
    import time
    log_time = att.log_time_ns or time.time_ns()
    fields = (struct.pack('<QQ', log_time, log_time) + _string(att.name) + _string(att.media_type)
              + struct.pack('<Q', len(att.data)) + att.data)
    rec = _record(OP_ATTACHMENT, fields + struct.pack('<I', zlib.crc32(fields)))
    index_tail = (struct.pack('<QQQ', log_time, log_time, len(att.data)) + _string(att.name)
                  + _string(att.media_type))
    return rec, index_tail


def write_records(f: BinaryIO, metadata: Mapping[str, Mapping[str, str]] = {},
                  attachments: Iterable[Attachment] = ()) -> list[Written]:
    """Write metadata records (name -> string map) and attachments at the position of ``f``."""
    out: list[Written] = []
    for name, values in metadata.items():
        rec, tail = _metadata(name, values)
        out.append(_put(f, rec, OP_METADATA_INDEX, tail))
    for att in attachments:
        rec, tail = _attachment(att)
        out.append(_put(f, rec, OP_ATTACHMENT_INDEX, tail))
    return out


def _put(f: BinaryIO, rec: bytes, index_op: int, tail: bytes) -> Written:
    """Write ``rec``; its index body is (offset, length) + the record kind's own fields."""
    offset = f.tell()
    f.write(rec)
    return Written(index_op, offset, len(rec), struct.pack('<QQ', offset, len(rec)) + tail)


# --------------------------------------------------------------------------- summary
def _tail(f: BinaryIO) -> tuple[int, int, list[tuple[int, bytes]]]:
    """(summary_start, summary_offset_start, summary records) of the finished MCAP file ``f``,
    read from its end (the data section is not read)."""
    size = f.seek(0, os.SEEK_END)
    if size < len(MAGIC) * 2 + _FOOTER_LEN:
        raise McapError('not a complete MCAP file (too short)')
    f.seek(0)
    head = f.read(len(MAGIC))
    f.seek(size - len(MAGIC) - _FOOTER_LEN)
    tail = f.read(_FOOTER_LEN + len(MAGIC))
    if head != MAGIC or tail[-len(MAGIC):] != MAGIC:
        raise McapError('not a complete MCAP file (no footer: was its writer killed?)')
    op, length, summary_start, summary_offset_start, _crc = struct.unpack_from('<BQQQI', tail)
    if op != OP_FOOTER or length != 20:
        raise McapError('MCAP footer not found')
    if summary_start == 0 or not summary_start <= summary_offset_start <= size:
        raise McapError('MCAP file without a (valid) summary section')
    f.seek(summary_start)
    summary = f.read(summary_offset_start - summary_start)
    records, pos = [], 0
    while pos < len(summary):
        op, length = struct.unpack_from('<BQ', summary, pos)
        records.append((op, summary[pos + 9:pos + 9 + length]))
        pos += 9 + length
    return summary_start, summary_offset_start, records


def _summary(records: list[tuple[int, bytes]], added: list[Written], summary_start: int) -> bytes:
    """The summary section from ``summary_start`` on: the old records with ``added``'s index
    records and counts, the summary offsets, the footer (with its CRC) and the closing magic."""
    n_att = sum(1 for w in added if w.index_op == OP_ATTACHMENT_INDEX)
    n_meta = sum(1 for w in added if w.index_op == OP_METADATA_INDEX)
    groups: dict[int, list[bytes]] = {}
    for op, body in records:
        if op == OP_SUMMARY_OFFSET:
            continue                       # recomputed below
        if op == OP_STATISTICS:            # attachment_count at byte 14, metadata_count at 18
            att, meta = struct.unpack_from('<II', body, 14)
            body = body[:14] + struct.pack('<II', att + n_att, meta + n_meta) + body[22:]
        groups.setdefault(op, []).append(body)
    for w in added:
        groups.setdefault(w.index_op, []).append(w.index_body)
    out, offsets = bytearray(), bytearray()
    for op, bodies in groups.items():
        start = summary_start + len(out)
        for body in bodies:
            out += _record(op, body)
        offsets += _record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', op, start, summary_start + len(out) - start))
    offset_start = summary_start + len(out)
    out += offsets
    footer_head = struct.pack('<BQQQ', OP_FOOTER, 20, summary_start, offset_start)
    crc = zlib.crc32(bytes(out) + footer_head)   # from the summary's start through summary_offset_start
    return bytes(out) + footer_head + struct.pack('<I', crc) + MAGIC


def index_records(path: Path, written: list[Written]) -> None:
    """Add the indexes of records written earlier (:func:`write_records`) to the summary of the
    finished MCAP file ``path``, in place. Interrupted, the file has no footer: the state of a
    killed writer, which ``bag_io.repair`` recovers (records included)."""
    if not written:
        return
    with open(path, 'r+b') as f:
        summary_start, _offset_start, records = _tail(f)   # McapError before anything is changed
        summary = _summary(records, written, summary_start)
        f.seek(summary_start)
        f.truncate()
        f.write(summary)
        f.flush()
        os.fsync(f.fileno())


def append_records(path: Path, metadata: Mapping[str, Mapping[str, str]] = {},
                   attachments: Iterable[Attachment] = ()) -> None:
    """Add records to the finished MCAP file ``path``: a new complete file (the data section,
    the records, a new Data End and summary) replaces it atomically."""
    path = Path(path)
    with open(path, 'rb') as src:
        summary_start, _offset_start, records = _tail(src)
        data_end = summary_start - _DATA_END_LEN
        src.seek(data_end)
        if data_end < len(MAGIC) or src.read(1)[0] != OP_DATA_END:
            raise McapError(f'{path}: no Data End record before the summary')
        fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', dir=path.parent)
        try:
            os.chmod(tmp, os.stat(path).st_mode & 0o7777)   # the bag file keeps its permissions
            with os.fdopen(fd, 'wb') as f:
                src.seek(0)
                left = data_end
                while left:
                    block = src.read(min(left, 1 << 22))
                    if not block:
                        raise McapError(f'{path}: shorter than its summary says')
                    f.write(block)
                    left -= len(block)
                written = write_records(f, metadata, attachments)
                f.write(_record(OP_DATA_END, struct.pack('<I', 0)))   # data section CRC not computed (0)
                f.write(_summary(records, written, f.tell()))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
