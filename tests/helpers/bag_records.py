"""Reading a bag's provenance with other code than the product's: the `mcap` library for MCAP
records (through the summary indexes and by a linear scan with CRC checks), plain files and YAML
for a sqlite3 bag, git itself for the commit."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import yaml

from graph import ROOT

RECORD = 'isac.provenance'


def git_head() -> str:
    return subprocess.run(['git', '-C', str(ROOT), 'rev-parse', 'HEAD'], capture_output=True, text=True,
                          check=True).stdout.strip()


def git_dirty() -> bool:
    return bool(subprocess.run(['git', '-C', str(ROOT), 'status', '--porcelain', '--untracked-files=no'],
                               capture_output=True, text=True, check=True).stdout.strip())


def git_diff_sha256() -> str:
    import hashlib
    diff = subprocess.run(['git', '-C', str(ROOT), 'diff', 'HEAD', '--binary'], capture_output=True, check=True).stdout
    return hashlib.sha256(diff).hexdigest()


def bag_info(bag: Path) -> dict:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def mcap_records(bag: Path) -> tuple[dict[str, dict], dict[str, bytes]]:
    """(metadata records name -> map, attachments name -> data) of the bag's MCAP file, found
    through the summary's indexes; a linear scan (CRCs checked) must find the same."""
    from mcap.reader import NonSeekingReader, make_reader
    (path,) = list(bag.glob('*.mcap'))
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = {a.name: a.data for a in reader.iter_attachments()}
        stats = reader.get_summary().statistics
    assert (stats.metadata_count, stats.attachment_count) == (len(meta), len(atts))
    with open(path, 'rb') as f:
        linear = NonSeekingReader(f, validate_crcs=True)
        assert {a.name: a.data for a in linear.iter_attachments()} == atts
    with open(path, 'rb') as f:
        assert {m.name: dict(m.metadata) for m in NonSeekingReader(f).iter_metadata()} == meta
    return meta, atts


def custom_record(bag: Path) -> dict:
    """The provenance map as metadata.yaml's custom_data holds it (JSON)."""
    return json.loads(bag_info(bag)['custom_data'][RECORD])


def sqlite_attachments(bag: Path) -> dict[str, bytes]:
    """The files a sqlite3 bag names in metadata.yaml as its attachments (beside the .db3)."""
    names = [n for n in bag_info(bag)['custom_data']['isac.attachments'].split(',') if n]
    return {n: (bag / n).read_bytes() for n in names}
