"""bag_io and recorder logic without ROS processes: the registered definitions hash like
ROS's own, a writer killed after a flush leaves a bag that repair() makes whole, topic and
QoS selection."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from isac_analysis.bag_io import BagError, BagWriter, check_bag, find_msg_file, load_typestore, repair
from isac_bringup.recorder import (BEST_EFFORT, LATCHED, RELIABLE, MISSION_TOPICS, discovered_plans,
                                   initial_plans, kind_from_publishers, summary_line)


def test_isac_definitions_hash_like_rosidl():
    ts = load_typestore()
    msg_dir = find_msg_file('isac_msgs/msg/Scenario').parent
    jsons = sorted(msg_dir.glob('*.json'))
    assert len(jsons) == 16
    for path in jsons:
        name = f'isac_msgs/msg/{path.stem}'
        want = [h['hash_string'] for h in json.loads(path.read_text())['type_hashes']
                if h['type_name'] == name][0]
        assert ts.hash_rihs01(name) == want, name


KILLED_WRITER = textwrap.dedent('''
    import os, signal, sys
    from isac_analysis.bag_io import BagWriter
    from rosbags.typesys import Stores, get_typestore
    w = BagWriter(sys.argv[1], sys.argv[2])
    w.__enter__()
    ts = w.typestore
    Str = ts.types['std_msgs/msg/String']
    w.add_topic('/a', 'std_msgs/msg/String')
    for i in range(int(sys.argv[3])):
        w.write('/a', 1000 + i, ts.serialize_cdr(Str(data=f'm{i}'), 'std_msgs/msg/String'))
    w.flush()
    for i in range(5):  # written after the last flush: lost on SIGKILL
        w.write('/a', 5000 + i, ts.serialize_cdr(Str(data='late'), 'std_msgs/msg/String'))
    os.kill(os.getpid(), signal.SIGKILL)
''')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_after_flush_is_repairable(tmp_path, storage):
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'bag'
    proc = subprocess.run([sys.executable, '-c', KILLED_WRITER, str(bag), storage, '50'])
    assert proc.returncode == -9
    with pytest.raises(BagError, match='not closed'):
        check_bag(bag)
    out, counts = repair(bag)
    assert counts == {'/a': 50}
    with AnyReader([out]) as reader:
        got = [reader.deserialize(raw, c.msgtype).data for c, _t, raw in reader.messages()]
    assert got == [f'm{i}' for i in range(50)]


def test_writer_refuses_existing_output(tmp_path):
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path, 'mcap')
    with pytest.raises(BagError, match='storage'):
        BagWriter(tmp_path / 'new', 'rosbag')


def test_check_bag_messages(tmp_path):
    with pytest.raises(BagError, match='does not exist'):
        check_bag(tmp_path / 'nope')
    (tmp_path / 'file').write_text('x')
    with pytest.raises(BagError, match='not a rosbag2 bag directory'):
        check_bag(tmp_path / 'file')
    with pytest.raises(BagError, match='no metadata.yaml'):
        check_bag(tmp_path)


def test_qos_kind_from_publishers():
    assert kind_from_publishers([]) == RELIABLE
    assert kind_from_publishers([(True, True)]) == LATCHED
    assert kind_from_publishers([(True, True), (True, False)]) == RELIABLE
    assert kind_from_publishers([(True, True), (False, False)]) == BEST_EFFORT


def test_topic_selection():
    known, unknown = initial_plans(['/isac/scenario', '/clock', '/my/topic'])
    assert [(p.topic, p.kind) for p in known] == [('/isac/scenario', LATCHED), ('/clock', BEST_EFFORT)]
    assert unknown == ['/my/topic']
    graph = [('/my/topic', ['std_msgs/msg/String']), ('/isac/new', ['std_msgs/msg/Int32']),
             ('/rosout', ['rcl_interfaces/msg/Log']), ('/other', ['std_msgs/msg/String']),
             ('/isac/scenario', ['isac_msgs/msg/Scenario'])]
    plans = discovered_plans(graph, {'/my/topic'}, r'^/(isac|uav)/', {'/isac/scenario'},
                             lambda t: [(True, True)])
    assert [(p.topic, p.msgtype, p.kind) for p in plans] == [
        ('/my/topic', 'std_msgs/msg/String', LATCHED), ('/isac/new', 'std_msgs/msg/Int32', LATCHED)]
    assert discovered_plans(graph, set(), '', set(), lambda t: []) == []
    assert len(MISSION_TOPICS) == 17


def test_summary_line():
    line = summary_line({'/b': 2, '/a': 1, '/c': 0}, Path('/x/bag'), 'mcap', True)
    assert line == 'recorder summary: 3 messages on 2 topics into /x/bag (mcap): /a=1, /b=2'
