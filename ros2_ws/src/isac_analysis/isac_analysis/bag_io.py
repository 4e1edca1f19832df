"""rosbag2 bags with the `rosbags` library: typestore, writer with periodic flush, reader
helpers and the repair of a bag whose writer was killed. No rclpy import.

Type definitions
    :func:`load_typestore` starts from rosbags' ROS 2 Kilted store and registers the
    ``.msg`` files installed in the ament index (``share/<pkg>/msg/*.msg``) of
    ``isac_msgs`` and of any other package whose type is recorded. The writer then embeds
    the full definition (with all dependencies) of every recorded type in the bag, so any
    rosbag2 reader decodes it without this project installed.

Metadata and attachments
    A :class:`BagWriter` may carry named metadata maps (string -> string) and attachments
    (files). MCAP: Metadata and Attachment records in the file (written at the start, indexed
    in the summary at close: :mod:`isac_analysis.mcap_records`); sqlite3: the attachments are
    files beside the ``.db3`` in the bag directory, named in ``custom_data``
    (``isac.attachments``, comma-separated). Either way each metadata map is also the JSON value
    of ``custom_data[name]`` in metadata.yaml (and in the rosbag2 metadata stored inside the
    bag, which agrees with metadata.yaml: ``ros_distro: kilted`` in both). :func:`attach`
    adds attachments to a closed bag (metrics.json once the mission is analysed).

Durability
    rosbags keeps an MCAP chunk (up to 1 MiB) in memory and commits SQLite only on close.
    :meth:`BagWriter.flush` closes the pending MCAP chunk and flushes the file (or commits
    the SQLite transaction), so a SIGKILL loses at most what arrived since the last flush.
    A killed writer leaves no ``metadata.yaml`` and, for MCAP, no summary/footer: rosbags
    (and rosbag2) refuse such a bag. :func:`repair` rebuilds a complete bag from the
    flushed part: ``python -m isac_analysis.bag_io repair BAG [--out DIR]``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sqlite3
import struct
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from isac_common.msgdefs import ensure_type, find_msg_file, share_dirs  # noqa: F401 (re-exported)
from . import mcap_records
from .mcap_records import Attachment

ROS_DISTRO = 'kilted'   # the distribution of the message definitions (rosbags' Kilted store)
STORAGES: dict[str, StoragePlugin] = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
_MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(Exception):
    """A bag cannot be written, read or repaired; the message is one line for the user."""


# --------------------------------------------------------------------------- typestore
def load_typestore(packages: Iterable[str] = ('isac_msgs',)) -> Typestore:
    """Kilted typestore plus every installed ``.msg`` of ``packages`` (ament index)."""
    ts = get_typestore(Stores.ROS2_KILTED)
    for pkg in packages:
        found = False
        for share in share_dirs():
            msg_dir = share / pkg / 'msg'
            if msg_dir.is_dir():
                found = True
                for path in sorted(msg_dir.glob('*.msg')):
                    if not ensure_type(ts, f'{pkg}/msg/{path.stem}'):
                        raise BagError(f'cannot register {pkg}/msg/{path.stem} from {path}')
                break
        if not found:
            raise BagError(f'package {pkg!r} has no share/{pkg}/msg in AMENT_PREFIX_PATH '
                           f'(is the workspace sourced?)')
    return ts


# --------------------------------------------------------------------------- QoS
def make_qos(*, reliable: bool = True, transient_local: bool = False, depth: int = 10) -> Qos:
    """A rosbags QoS record (what ``offered_qos_profiles`` stores for a connection)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


# --------------------------------------------------------------------------- writing
@dataclass
class BagWriter:
    """A rosbags ``Writer`` with lazily added connections, per-topic counts and ``flush``.

    Use it as a context manager; like ``Writer`` it aborts the bag (no metadata.yaml) if
    the block raises, so callers catch their stop conditions inside the block.
    """

    path: Path
    storage: str = 'mcap'
    typestore: Typestore = field(default_factory=load_typestore)
    counts: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)   # record name -> map
    attachments: list[Attachment] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.storage not in STORAGES:
            raise BagError(f'storage {self.storage!r} not supported (use one of {", ".join(STORAGES)})')
        if self.path.exists():
            raise BagError(f'output {self.path} exists already; choose a new bag directory')
        if not self.path.parent.is_dir():
            raise BagError(f'parent directory of output {self.path} does not exist')
        for att in self.attachments:
            _check_attachment_name(att.name)
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[self.storage])
        self._connections: dict[str, object] = {}

    def __enter__(self) -> 'BagWriter':
        self._writer.__enter__()
        for name, values in self.metadata.items():
            self._writer.set_custom_data(name, json.dumps(values, sort_keys=True))
        storage = self._writer.storage
        if self.storage == 'mcap':
            # after the header, before the first chunk: on disk with the first flush
            written = mcap_records.write_records(storage.bio, self.metadata, self.attachments)
        else:
            written = []
            for att in self.attachments:
                _write_atomic(self.path / att.name, att.data)
            if self.attachments:
                self._writer.set_custom_data(ATTACHMENTS_KEY, ','.join(a.name for a in self.attachments))
        close = storage.close

        def close_with_records(version: int, metadata: str) -> None:
            close(version, metadata.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}'))
            try:
                mcap_records.index_records(storage.path, written)
            except mcap_records.McapError as exc:   # raised before any change: records stay, unindexed
                print(f'bag_io: warning: {storage.path}: records not indexed: {exc}', file=sys.stderr)
        storage.close = close_with_records
        self._sync()  # the MCAP header sits in a Python buffer until the first flush
        return self

    def __exit__(self, *exc: object) -> bool:
        result = self._writer.__exit__(*exc)  # type: ignore[arg-type]
        if exc[0] is None:
            _set_ros_distro(self.path / 'metadata.yaml')
        return result

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Add the connection of ``topic`` (idempotent). Raises BagError for unknown types."""
        if topic in self._connections:
            return
        if not ensure_type(self.typestore, msgtype):
            raise BagError(f'no message definition for {msgtype} (topic {topic}): not in the '
                           f'Kilted store and no installed .msg file')
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos))
        self.counts.setdefault(topic, 0)

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR, with its 4-byte header) message at ``t_ns``."""
        self._writer.write(self._connections[topic], int(t_ns), data)  # type: ignore[arg-type]
        self.counts[topic] += 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def flush(self) -> None:
        """Make everything written so far durable on disk (bounded loss on SIGKILL).

        Reaches into the rosbags storage backends (``close_chunk``/``bio`` of MCAP, ``conn``
        of SQLite); tests/test_recorder.py kills a recorder and repairs its bag, so a change
        in those internals shows up as a failing test, not as silent data loss.
        """
        storage = getattr(self._writer, 'storage', None)
        if storage is not None and hasattr(storage, 'close_chunk') and storage.chunk.bio.tell():
            storage.close_chunk()
        self._sync()

    def _sync(self) -> None:
        storage = getattr(self._writer, 'storage', None)
        if storage is None:
            return
        if hasattr(storage, 'bio'):
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        elif hasattr(storage, 'conn'):
            storage.conn.commit()


ATTACHMENTS_KEY = 'isac.attachments'   # custom_data of a sqlite3 bag: its attachment files
_RESERVED_NAMES = {'metadata.yaml'}


def _check_attachment_name(name: str) -> None:
    """A plain file name (sqlite3 bags keep attachments as files beside the .db3)."""
    if not name or name in _RESERVED_NAMES or Path(name).name != name or name.startswith('.'):
        raise BagError(f'attachment name {name!r} not allowed (a plain file name, not '
                       f'{", ".join(sorted(_RESERVED_NAMES))})')


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f'.{path.name}.tmp')
    with open(tmp, 'wb') as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _bag_info(bag: Path) -> dict:
    import yaml
    check_bag(bag)
    try:
        return yaml.safe_load((Path(bag) / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'{bag}/metadata.yaml is not a rosbag2 metadata file ({exc})') from None


def bag_metadata(bag: Path, name: str) -> dict[str, str] | None:
    """The metadata map ``name`` a :class:`BagWriter` stored in ``bag`` (None: the bag has none)."""
    raw = (_bag_info(bag).get('custom_data') or {}).get(name)
    try:
        values = json.loads(raw) if isinstance(raw, str) else None
    except ValueError:
        return None
    return {str(k): str(v) for k, v in values.items()} if isinstance(values, dict) else None


def attach(bag: Path, attachments: Sequence[Attachment]) -> None:
    """Add attachments to the closed bag ``bag``. MCAP: a new complete file replaces the old one
    atomically; sqlite3: files beside the .db3, named in metadata.yaml and in the .db3's own
    metadata (one transaction)."""
    import yaml
    bag = Path(bag)
    info = _bag_info(bag)
    src = storage_file(bag)
    if src is None:
        raise BagError(f'{bag}: no .mcap or .db3 storage file')
    if src.suffix == '.mcap':
        try:
            mcap_records.append_records(src, attachments=attachments)
        except mcap_records.McapError as exc:
            raise BagError(f'{src}: {exc}') from None
        return
    for att in attachments:
        _check_attachment_name(att.name)
        _write_atomic(bag / att.name, att.data)
    custom = dict(info.get('custom_data') or {})
    names = [n for n in custom.get(ATTACHMENTS_KEY, '').split(',') if n]
    custom[ATTACHMENTS_KEY] = ','.join(names + [a.name for a in attachments if a.name not in names])
    info['custom_data'] = custom
    conn = sqlite3.connect(str(src))
    try:
        with conn:
            conn.execute('UPDATE metadata SET metadata = ?', (yaml.safe_dump(info, sort_keys=False).strip(),))
    finally:
        conn.close()
    _write_atomic(bag / 'metadata.yaml', yaml.safe_dump({'rosbag2_bagfile_information': info},
                                                        sort_keys=False).encode())


def _set_ros_distro(metadata: Path) -> None:
    """rosbags writes ``ros_distro: rosbags``; the messages are ROS 2 Kilted's (the
    typestore and the wheels), so the bag says so, as rosbag2 would."""
    if not metadata.is_file():
        return
    text = metadata.read_text()
    fixed = text.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}')
    if fixed != text:
        tmp = metadata.with_suffix('.yaml.tmp')
        tmp.write_text(fixed)
        os.replace(tmp, metadata)


# --------------------------------------------------------------------------- reading
def bag_directory(path: Path) -> Path:
    """The bag directory named by a bag directory, its .mcap/.db3 file, or a mission output
    directory holding ``bag/``."""
    path = Path(path)
    if path.is_file() and path.suffix in ('.mcap', '.db3'):
        return path.parent
    if path.is_dir() and not (path / 'metadata.yaml').exists() and (path / 'bag').is_dir():
        return path / 'bag'
    return path


def storage_file(bag: Path) -> Path | None:
    """The single storage file (.mcap or .db3) of a bag directory (or the file itself)."""
    bag = Path(bag)
    if bag.is_file() and bag.suffix in ('.mcap', '.db3'):
        return bag
    files = sorted(bag.glob('*.mcap')) + sorted(bag.glob('*.db3')) if bag.is_dir() else []
    return files[0] if files else None


def check_bag(bag: Path) -> None:
    """Raise BagError with one clear line if ``bag`` is not a readable rosbag2 bag dir."""
    bag = Path(bag)
    if not bag.exists():
        raise BagError(f'bag {bag} does not exist')
    if not bag.is_dir():
        raise BagError(f'{bag} is not a rosbag2 bag directory')
    if not (bag / 'metadata.yaml').is_file():
        if storage_file(bag) is not None:
            raise BagError(f'bag {bag} was not closed (no metadata.yaml: writer killed?); repair it '
                           f'with: ./isac exec python -m isac_analysis.bag_io repair {bag}')
        raise BagError(f'{bag} is not a rosbag2 bag (no metadata.yaml)')


def open_reader(bag: Path):  # -> rosbags.highlevel.AnyReader (opened)
    """An opened AnyReader on ``bag`` using only the definitions stored in the bag."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    check_bag(bag)
    reader = AnyReader([Path(bag)])
    try:
        reader.open()
    except (AnyReaderError, Exception) as exc:  # rosbags raises several error types
        raise BagError(f'cannot read bag {bag}: {exc}') from None
    return reader


# --------------------------------------------------------------------------- repair
@dataclass
class RepairedData:
    """What could be recovered from a damaged storage file."""

    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)   # type -> (encoding, def)
    topics: dict[str, tuple[str, list[Qos]]] = field(default_factory=dict)  # topic -> (type, qos)
    messages: list[tuple[str, int, bytes]] = field(default_factory=list)  # (topic, t_ns, data)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)    # MCAP metadata records
    attachments: list[Attachment] = field(default_factory=list)          # MCAP attachments
    truncated_bytes: int = 0


class _Buf:
    """Little-endian cursor over bytes; raises EOFError past the end."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise EOFError
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack('<H', self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack('<I', self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack('<Q', self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode()

    def left(self) -> int:
        return len(self.data) - self.pos


def _mcap_records(buf: _Buf) -> Iterator[tuple[int, _Buf]]:
    """Complete records (opcode, body) until the end or the first truncated record."""
    while buf.left() >= 9:
        start = buf.pos
        op = buf.take(1)[0]
        length = buf.u64()
        if buf.left() < length:
            buf.pos = start
            return
        yield op, _Buf(buf.take(length))


def _scan_mcap(path: Path) -> RepairedData:
    data = path.read_bytes()
    if len(data) < len(_MCAP_MAGIC) and _MCAP_MAGIC.startswith(data):
        return RepairedData()  # killed before anything reached the disk
    if not data.startswith(_MCAP_MAGIC):
        raise BagError(f'{path} is not an MCAP file')
    out = RepairedData()
    schemas: dict[int, tuple[str, str, str]] = {}
    channels: dict[int, str] = {}
    top = _Buf(data)
    top.pos = len(_MCAP_MAGIC)

    def handle(op: int, rec: _Buf, depth: int) -> None:
        if op == 0x03:      # schema: id, name, encoding, data
            sid, name, enc = rec.u16(), rec.string(), rec.string()
            schemas[sid] = (name, enc, rec.take(rec.u32()).decode())
            out.schemas[name] = (enc, schemas[sid][2])
        elif op == 0x04:    # channel: id, schema id, topic, encoding, metadata map
            cid, sid, topic, _enc = rec.u16(), rec.u16(), rec.string(), rec.string()
            meta, mbuf = {}, _Buf(rec.take(rec.u32()))
            while mbuf.left():
                key = mbuf.string()
                meta[key] = mbuf.string()
            channels[cid] = topic
            qos = parse_qos(meta['offered_qos_profiles']) if meta.get('offered_qos_profiles') else []
            out.topics[topic] = (schemas[sid][0], qos)
        elif op == 0x05:    # message: channel, sequence, log time, publish time, data
            cid, _seq, log_time, _pub = rec.u16(), rec.u32(), rec.u64(), rec.u64()
            out.messages.append((channels[cid], log_time, rec.take(rec.left())))
        elif op == 0x06 and depth == 0:  # chunk: times, size, crc, compression, records
            rec.u64(), rec.u64()
            size, _crc, compression = rec.u64(), rec.u32(), rec.string()
            body = rec.take(rec.u64())
            if compression == 'zstd':
                try:
                    from compression import zstd  # type: ignore[import-not-found]
                except ImportError:
                    from backports import zstd  # type: ignore[no-redef]
                body = zstd.decompress(body)
            elif compression:
                raise BagError(f'{path}: chunk compression {compression!r} not supported')
            inner = _Buf(body[:size])
            for iop, irec in _mcap_records(inner):
                handle(iop, irec, depth + 1)
        elif op == 0x09:    # attachment: log time, create time, name, media type, data, crc
            log_time, _create = rec.u64(), rec.u64()
            name, media_type = rec.string(), rec.string()
            out.attachments.append(Attachment(name, rec.take(rec.u64()), media_type, log_time))
        elif op == 0x0C:    # metadata: name, map (rosbags writes its own 'rosbag2' record again)
            name, mbuf = rec.string(), _Buf(rec.take(rec.u32()))
            values = {}
            while mbuf.left():
                key = mbuf.string()
                values[key] = mbuf.string()
            if name != 'rosbag2':
                out.metadata[name] = values
        # everything else (indexes, statistics, footer) is rebuilt by the writer

    complete = False
    for op, rec in _mcap_records(top):
        if op == 0x02:  # footer: the file was complete after all
            complete = True
            break
        handle(op, rec, 0)
    out.truncated_bytes = 0 if complete else top.left()
    return out


def _scan_sqlite(path: Path) -> RepairedData:
    out = RepairedData()
    with tempfile.TemporaryDirectory() as tmp:
        # Work on a copy: opening read-write rolls back a hot journal, which we must not
        # do to the user's only copy.
        copy = Path(tmp) / path.name
        for suffix in ('', '-journal', '-wal', '-shm'):
            src = path.with_name(path.name + suffix)
            if src.exists():
                shutil.copy2(src, copy.with_name(copy.name + suffix))
        conn = sqlite3.connect(str(copy))
        try:
            for name, enc, text in conn.execute(
                    'SELECT topic_type, encoding, encoded_message_definition FROM message_definitions'):
                out.schemas[name] = (enc, text)
            ids = {}
            for tid, name, typ, qos in conn.execute(
                    'SELECT id, name, type, offered_qos_profiles FROM topics'):
                ids[tid] = name
                out.topics[name] = (typ, parse_qos(qos) if qos else [])
            for tid, stamp, blob in conn.execute(
                    'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id'):
                out.messages.append((ids[tid], stamp, bytes(blob)))
        except sqlite3.DatabaseError as exc:
            raise BagError(f'{path}: cannot read SQLite bag: {exc}') from None
        finally:
            conn.close()
    return out


def repair(bag: Path, out: Path | None = None, storage: str | None = None) -> tuple[Path, dict[str, int]]:
    """Rebuild a complete bag from the flushed part of a bag whose writer was killed.

    ``out`` defaults to ``<bag>.repaired``; ``storage`` defaults to the damaged bag's.
    Returns the new bag path and its per-topic message counts.
    """
    bag = Path(bag)
    src = storage_file(bag)
    if src is None:
        raise BagError(f'{bag}: no .mcap or .db3 storage file to repair')
    data = _scan_mcap(src) if src.suffix == '.mcap' else _scan_sqlite(src)
    if not data.messages:
        raise BagError(f'{bag}: nothing recoverable (no complete message was flushed)')
    out = Path(out) if out else bag.with_name(bag.name + '.repaired')
    storage = storage or ('mcap' if src.suffix == '.mcap' else 'sqlite3')
    # Definitions come from the damaged bag itself, not from this installation.
    ts = get_typestore(Stores.EMPTY)
    types: dict = {}
    for name, (enc, text) in data.schemas.items():
        if enc != 'ros2msg':
            raise BagError(f'{bag}: definition encoding {enc!r} of {name} not supported')
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    writer = BagWriter(out, storage, typestore=ts, metadata=data.metadata, attachments=data.attachments)
    with writer:
        for topic, (typ, qos) in data.topics.items():
            writer.add_topic(topic, typ, qos)
        for topic, stamp, raw in sorted(data.messages, key=lambda m: m[1]):
            writer.write(topic, stamp, raw)
    return out, dict(writer.counts)


def main(argv: list[str] | None = None) -> int:
    """``python -m isac_analysis.bag_io repair BAG [--out DIR]`` / ``info BAG``."""
    parser = argparse.ArgumentParser(prog='python -m isac_analysis.bag_io')
    sub = parser.add_subparsers(dest='cmd', required=True)
    rep = sub.add_parser('repair', help='rebuild a complete bag from a killed recorder\'s output')
    rep.add_argument('bag', type=Path)
    rep.add_argument('--out', type=Path, default=None, help='new bag directory (default BAG.repaired)')
    info = sub.add_parser('info', help='topics, types and message counts of a bag')
    info.add_argument('bag', type=Path)
    args = parser.parse_args(argv)
    try:
        if args.cmd == 'repair':
            out, counts = repair(args.bag, args.out)
            print(f'repaired {args.bag} -> {out}: {sum(counts.values())} messages on {len(counts)} topics')
            return 0
        reader = open_reader(args.bag)
        try:
            for conn in reader.connections:
                print(f'{conn.topic}  {conn.msgtype}  {conn.msgcount}')
        finally:
            reader.close()
        return 0
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
