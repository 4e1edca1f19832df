"""ROS 2 message definitions from the installed ``.msg`` files (the ament index) through a
`rosbags` typestore: the one place a type and its dependencies are registered, and the full
definition text (the type's fields, then each dependency after a ``MSG: pkg/Type`` separator) is
made.  The recorder embeds that text in every bag; the live view advertises it as a channel's
``ros2msg`` schema, so a viewer decodes the CDR bytes as recorded.  No rclpy import."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore


def share_dirs() -> list[Path]:
    """``share`` directories of every prefix on AMENT_PREFIX_PATH (the ament index)."""
    return [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def find_msg_file(msgtype: str) -> Path | None:
    """The installed ``.msg`` file of ``pkg/msg/Name`` (or ``pkg/Name``), if any."""
    parts = msgtype.split('/')
    if len(parts) not in (2, 3):
        return None
    pkg, name = parts[0], parts[-1]
    for share in share_dirs():
        path = share / pkg / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    return None


def ensure_type(ts: Typestore, msgtype: str) -> bool:
    """Register ``msgtype`` and its dependencies from the installed ``.msg`` files unless the
    store already knows it. Returns False if the type cannot be found."""
    if msgtype in ts.fielddefs:
        return True
    pending, types = [msgtype], {}
    while pending:
        name = pending.pop()
        if name in ts.fielddefs or name in types:
            continue
        path = find_msg_file(name)
        if path is None:
            return False
        parsed = get_types_from_msg(path.read_text(), name)
        types.update(parsed)
        # Nested fields name their types; queue those the store does not have yet.
        for _, fdef in parsed[name][1]:
            for ref in _referenced_types(fdef):
                if ref not in ts.fielddefs and ref not in types:
                    pending.append(ref)
    ts.register(types)
    return msgtype in ts.fielddefs


def _referenced_types(fdef: object) -> Iterator[str]:
    """Message type names referenced by a rosbags field definition tuple."""
    if isinstance(fdef, tuple):
        for item in fdef:
            if isinstance(item, str) and '/msg/' in item:
                yield item
            elif isinstance(item, tuple):
                yield from _referenced_types(item)


def definition_text(msgtype: str, ts: Typestore | None = None) -> str:
    """The full ``ros2msg`` definition of ``msgtype`` (with its dependencies), as a bag embeds it.
    Raises KeyError if the type is neither in the Kilted store nor installed."""
    ts = ts if ts is not None else get_typestore(Stores.ROS2_KILTED)
    if not ensure_type(ts, msgtype):
        raise KeyError(f'message type {msgtype} is not installed (no .msg file in AMENT_PREFIX_PATH)')
    return ts.generate_msgdef(msgtype, ros_version=2)[0]


def message_class(msgtype: str) -> type:
    """The generated Python class of ``pkg/msg/Type`` (imports the package's ``msg`` module)."""
    from importlib import import_module
    pkg, _, name = msgtype.split('/')
    return getattr(import_module(f'{pkg}.msg'), name)
