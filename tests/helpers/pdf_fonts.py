"""Test-local: the fonts a PDF embeds, read from its objects as `pdffonts` does (no matplotlib).

Every indirect object ``N G obj ... endobj`` is read, including those packed in object
streams (``/Type /ObjStm``, Flate-compressed); a font is a dictionary with ``/Type /Font``,
its kind the ``/Subtype`` (Type3, Type0, CIDFontType2, TrueType, Type1). The embedded
TrueType programs (``/FontFile2`` streams) are returned decompressed so a caller can open them
with fontTools.
"""
from __future__ import annotations

import re
import zlib
from pathlib import Path

OBJ = re.compile(rb'(\d+)\s+(\d+)\s+obj\b(.*?)\bendobj', re.S)
STREAM = re.compile(rb'stream\r?\n(.*?)\r?\nendstream', re.S)


def _objects(pdf: bytes) -> dict[int, bytes]:
    objs = {int(m.group(1)): m.group(3) for m in OBJ.finditer(pdf)}
    for body in list(objs.values()):
        if b'/ObjStm' not in body:
            continue
        head = body[:body.find(b'stream')]
        n = int(re.search(rb'/N\s+(\d+)', head).group(1))
        first = int(re.search(rb'/First\s+(\d+)', head).group(1))
        data = _stream(body)
        nums = [int(x) for x in data[:first].split()]
        offs = [(nums[2 * i], nums[2 * i + 1]) for i in range(n)]
        for i, (num, off) in enumerate(offs):
            end = offs[i + 1][1] if i + 1 < n else len(data) - first
            objs[num] = data[first + off:first + end]
    return objs


def _stream(body: bytes) -> bytes:
    m = STREAM.search(body)
    raw = m.group(1) if m else b''
    return zlib.decompress(raw) if b'/FlateDecode' in body[:body.find(b'stream')] else raw


def fonts(path: Path) -> list[dict]:
    """One dict per font object: subtype, base font name, and the decompressed TrueType program
    (``program``, bytes) when its descriptor embeds one as /FontFile2."""
    objs = _objects(Path(path).read_bytes())
    out = []
    for body in objs.values():
        head = body.split(b'stream')[0]
        if not re.search(rb'/Type\s*/Font\b', head):
            continue
        sub = re.search(rb'/Subtype\s*/(\w+)', head)
        base = re.search(rb'/BaseFont\s*/([^\s/<>\[\]]+)', head)
        font = {'subtype': sub.group(1).decode() if sub else None,
                'base_font': base.group(1).decode() if base else None, 'program': None}
        desc = re.search(rb'/FontDescriptor\s+(\d+)\s+\d+\s+R', head)
        if desc and int(desc.group(1)) in objs:
            ff = re.search(rb'/FontFile2\s+(\d+)\s+\d+\s+R', objs[int(desc.group(1))])
            if ff and int(ff.group(1)) in objs:
                font['program'] = _stream(objs[int(ff.group(1))])
        out.append(font)
    return out
