"""Test-local: compare two rosbag2 bags topic by topic (types, counts, raw payloads in
order) and report the span of their receive times.

    python bag_compare.py BAG_A BAG_B     -> prints a summary; exit 1 on any difference
"""
from __future__ import annotations

import sys
from pathlib import Path

from rosbags.highlevel import AnyReader


def read_bag(bag: Path) -> tuple[dict[str, str], dict[str, list[bytes]], dict[str, list[int]]]:
    """(topic -> type, topic -> raw payloads in order, topic -> log times ns)."""
    types, data, stamps = {}, {}, {}
    with AnyReader([Path(bag)]) as reader:
        for c in reader.connections:
            types[c.topic] = c.msgtype
            data.setdefault(c.topic, [])
            stamps.setdefault(c.topic, [])
        for conn, t, raw in reader.messages():
            data[conn.topic].append(bytes(raw))
            stamps[conn.topic].append(t)
    return types, data, stamps


def recorded(bag: Path, which) -> int:
    """Messages of the topics ``which`` accepts in the (still open) MCAP files of ``bag``."""
    from isac_analysis.bag_io import _scan_mcap
    return sum(1 for f in Path(bag).glob('*.mcap') for m in _scan_mcap(f).messages if which(m[0]))


def _is_subsequence(sub: list[bytes], seq: list[bytes]) -> bool:
    it = iter(seq)
    return all(any(x == y for y in it) for x in sub)


def differences(a: Path, b: Path, best_effort: tuple[str, ...] = ()) -> list[str]:
    """Human-readable differences (empty when the bags carry the same messages).  On a
    ``best_effort`` topic B may miss messages (DDS may drop them) but must hold at least one,
    each one of A's payloads, in A's order."""
    ta, da, _ = read_bag(a)
    tb, db, _ = read_bag(b)
    out = []
    for topic in sorted(set(ta) | set(tb)):
        if topic not in ta or topic not in tb:
            out.append(f'{topic}: only in {"A" if topic in ta else "B"}')
            continue
        if ta[topic] != tb[topic]:
            out.append(f'{topic}: type {ta[topic]} != {tb[topic]}')
        if topic in best_effort:
            if not db[topic] or not _is_subsequence(db[topic], da[topic]):
                out.append(f'{topic}: {len(db[topic])} messages in B are not an ordered subset of A\'s')
            continue
        if len(da[topic]) != len(db[topic]):
            out.append(f'{topic}: count {len(da[topic])} != {len(db[topic])}')
        else:
            bad = [i for i, (x, y) in enumerate(zip(da[topic], db[topic])) if x != y]
            if bad:
                out.append(f'{topic}: {len(bad)} payloads differ (first at #{bad[0]})')
    return out


def span_s(bag: Path) -> float:
    """Seconds from the first to the last message of the bag."""
    _, _, stamps = read_bag(bag)
    allt = [t for ts in stamps.values() for t in ts]
    return (max(allt) - min(allt)) * 1e-9


if __name__ == '__main__':
    diffs = differences(Path(sys.argv[1]), Path(sys.argv[2]))
    print(f'span A {span_s(Path(sys.argv[1])):.3f} s, span B {span_s(Path(sys.argv[2])):.3f} s')
    print('\n'.join(diffs) if diffs else 'identical: same topics, types, counts and payloads')
    sys.exit(1 if diffs else 0)
