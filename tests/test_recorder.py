"""The recorder as a real process: every mission topic (all isac_msgs types, Odometry, Path,
Clock) published from another process, a latched one before the recorder starts; stopped
by SIGINT / SIGTERM / parent death; bags in MCAP and SQLite decoded with rosbags using only
the definitions in the bag (and MCAP independently with mcap_ros2) and compared field by
field and byte by byte with what was published; SIGKILL leaves a repairable bag; another
node crashing does not disturb it; bad output and empty recordings fail loudly."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graph import ISAC, ROOT, latched_qos, python_cmd

HELPERS = Path(__file__).parent / 'helpers'
sys.path.insert(0, str(HELPERS))
from bag_samples import LATCHED, assert_same, samples  # noqa: E402

EXTRA_TOPIC = '/isac/extra/note'  # not in the table: found by discovery (include_regex)


def qos_for(topic: str):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    if topic in LATCHED:
        return latched_qos()
    if topic == '/clock':
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    return 10


def start_recorder(graph, out: Path, **params):
    proc = graph.run_node('recorder', 'isac_bringup', 'recorder',
                          # random field values: byte-faithful recording is under test, not content checks
                          params={'output': str(out), 'check_content': False, **params}, ready_nodes=['recorder'])
    proc.wait_for_output('recorder ready', stream='stderr', timeout=20)
    return proc


def parse_summary(text: str) -> dict[str, int]:
    line = [ln for ln in text.splitlines() if ln.startswith('recorder summary:')][-1]
    per_topic = line.rsplit(': ', 1)[1]
    return {} if per_topic == 'none' else {k: int(v) for k, v in
                                           (item.split('=') for item in per_topic.split(', '))}


def wait_matched(pub, timeout: float = 15.0) -> None:
    """Until the publisher itself has matched the recorder's reader (the graph cache can
    know the reader a little before the writer does; volatile messages sent in between
    are lost)."""
    _wait_until(lambda: pub.get_subscription_count() >= 1, timeout,
                f'recorder did not match {pub.topic_name}')


def publish_all(test_node, proc, seed: int, before=None):
    """Publish one sample per topic (3 on /isac/comm/rates, one on a topic only discovery
    can find, /clock until the recorder has one: best effort may drop); wait until the
    recorder logged each topic's first message."""
    from std_msgs.msg import String
    msgs = samples(seed)
    pubs = dict(before or {})
    sent: dict[str, list] = {}
    for topic, (typ, msg) in msgs.items():
        if topic in pubs:  # already published before the recorder started
            sent[topic] = [msg]
            continue
        pubs[topic] = test_node.publisher(type(msg), topic, qos_for(topic))
    for topic, (typ, msg) in msgs.items():
        if topic in sent:
            continue
        wait_matched(pubs[topic])
        batch = [msg]
        if topic == '/isac/comm/rates':
            for k in range(2):
                extra = type(msg)()
                extra.weighted_sum_rate, extra.slot = 0.5 + k, k
                batch.append(extra)
        for m in batch:
            pubs[topic].publish(m)
        sent[topic] = batch
    clock = sent['/clock']
    deadline = time.monotonic() + 10
    while 'first message on /clock' not in proc.output('stderr') and time.monotonic() < deadline:
        time.sleep(0.05)
        extra = type(clock[0])()
        extra.clock.sec = len(clock)
        clock.append(extra)
        pubs['/clock'].publish(extra)
    extra_pub = test_node.publisher(String, EXTRA_TOPIC, 10)
    pubs[EXTRA_TOPIC] = extra_pub
    wait_matched(extra_pub)  # the recorder found it by discovery
    extra_pub.publish(String(data='found by discovery'))
    sent[EXTRA_TOPIC] = [String(data='found by discovery')]
    for topic in sent:
        proc.wait_for_output(f'first message on {topic}', stream='stderr', timeout=15)
    return sent, pubs


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan's reaper may be slow)."""
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != 'Z'


def _wait_until(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'{what} within {timeout:.0f} s')
        time.sleep(0.05)


def read_bag(bag: Path):
    """topic -> (msgtype, [decoded], [raw bytes], qos of the connection), with rosbags
    using only the definitions stored in the bag (no default typestore)."""
    from rosbags.highlevel import AnyReader
    out = {}
    with AnyReader([bag]) as reader:
        for conn in reader.connections:
            out[conn.topic] = (conn.msgtype, [], [], conn.ext.offered_qos_profiles)
        for conn, _t, raw in reader.messages():
            out[conn.topic][1].append(reader.deserialize(raw, conn.msgtype))
            out[conn.topic][2].append(bytes(raw))
    return out


def check_bag(bag: Path, sent: dict[str, list], summary: dict[str, int]) -> None:
    from rclpy.serialization import deserialize_message
    from rosbags.interfaces import QosDurability, QosReliability
    content = read_bag(bag)
    assert set(content) == set(sent), set(content) ^ set(sent)
    for topic, msgs in sent.items():
        msgtype, decoded, raws, qos = content[topic]
        if topic == '/clock':  # best effort: allowed to lose some, never to alter one
            assert 1 <= len(decoded) <= len(msgs)
            assert all(deserialize_message(r, type(msgs[0])) in msgs for r in raws)
            continue
        assert len(decoded) == len(msgs), topic
        for m, d, raw in zip(msgs, decoded, raws):
            assert_same(m, d, topic)
            # The bag holds the CDR as DDS delivered it; rclpy reads it back equal. (No
            # byte comparison with serialize_message: padding and trailing bytes of its
            # buffer are unspecified.)
            assert deserialize_message(raw, type(m)) == m, topic
        assert summary[topic] == len(msgs), topic
        if topic in LATCHED:
            assert qos[0].durability == QosDurability.TRANSIENT_LOCAL and qos[0].depth == 1, topic
            assert qos[0].reliability == QosReliability.RELIABLE
        else:
            assert qos[0].durability == QosDurability.VOLATILE, topic
    assert sum(summary.values()) == sum(len(v[1]) for v in content.values())


@pytest.mark.parametrize('stop_signal,storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'mcap'),
                                                 (signal.SIGINT, 'sqlite3')],
                         ids=['sigint-mcap', 'sigterm-mcap', 'sigint-sqlite3'])
def test_records_every_topic_and_decodes_from_the_bag_alone(graph, test_node, tmp_path,
                                                             stop_signal, storage):
    bag = tmp_path / 'bag'
    # A latched message published before the recorder exists must still be recorded.
    early = samples(7)['/isac/scenario'][1]
    early_pub = test_node.publisher(type(early), '/isac/scenario', latched_qos())
    early_pub.publish(early)
    # sigint: a provenance request (record + files to attach, as `isac mission` writes it);
    # sigterm: none (the recorder's own record)
    request, attached = provenance_request(tmp_path) if stop_signal == signal.SIGINT else ('', {})
    proc = start_recorder(graph, bag, storage=storage, provenance=request)
    sent, pubs = publish_all(test_node, proc, 7, before={'/isac/scenario': early_pub})
    proc.signal(stop_signal)
    assert proc.wait_exit(15) == 0
    proc.join_output()
    summary = parse_summary(proc.output('stdout'))
    check_bag(bag, sent, summary)
    assert (bag / 'metadata.yaml').is_file()
    assert (bag / f'bag.{"mcap" if storage == "mcap" else "db3"}').is_file()
    for pub in pubs.values():
        test_node.node.destroy_publisher(pub)
    check_provenance(bag, storage, attached, own=not request)


def provenance_request(tmp_path: Path) -> tuple[str, dict[str, bytes]]:
    """A request file naming two files to attach, and those files' bytes."""
    import yaml
    files = {'scenario.yaml': b'name: test\n', 'params.yaml': b'recorder: {ros__parameters: {}}\n'}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    request = tmp_path / 'provenance.yaml'
    request.write_text(yaml.safe_dump({'record': {'flown_commit': 'c0ffee', 'seed': '7'},
                                       'attach': [str(tmp_path / n) for n in files]}))
    return str(request), files


def check_provenance(bag: Path, storage: str, attached: dict[str, bytes], own: bool) -> None:
    """The record and attachments read back (mcap library / metadata.yaml and the files beside the
    .db3), then a late attachment (metrics.json) added to the closed bag: still readable, and named."""
    from bag_records import RECORD, bag_info, custom_record, git_head, mcap_records, sqlite_attachments
    from isac_analysis.bag_io import Attachment, attach
    record = custom_record(bag)
    if own:   # the recorder's own record: this tree's commit (git asked here) and its command line
        assert record['flown_commit'] == git_head() and 'recorder' in record['command_line']
    else:
        # the request's record, and the recorder's namespace (root: the recorder was started at /)
        assert record == {'flown_commit': 'c0ffee', 'seed': '7', 'namespace': '/'}
    if storage == 'mcap':
        meta, atts = mcap_records(bag)
        assert meta[RECORD] == record and atts == attached
        inner = yaml_load(meta['rosbag2']['serialized_metadata'])
        assert inner == bag_info(bag) and inner['ros_distro'] == 'kilted'
    else:
        assert (sqlite_attachments(bag) if attached else {}) == attached
        assert bag_info(bag)['ros_distro'] == 'kilted'
    late = b'{"result": 1}\n'
    attach(bag, [Attachment('metrics.json', late, 'application/json')])
    got = mcap_records(bag)[1] if storage == 'mcap' else sqlite_attachments(bag)
    assert got == {**attached, 'metrics.json': late}
    read_bag(bag)   # rosbags still opens and decodes it
    if storage == 'sqlite3':   # the .db3's own metadata names it too
        import sqlite3
        (db,) = bag.glob('*.db3')
        (text,) = sqlite3.connect(str(db)).execute('SELECT metadata FROM metadata').fetchone()
        assert yaml_load(text)['custom_data']['isac.attachments'].split(',')[-1] == 'metrics.json'


def yaml_load(text: str):
    import yaml
    return yaml.safe_load(text)


def test_a_burst_on_a_latched_topic_is_recorded_whole(graph, test_node, tmp_path):
    """300 samples on a latched topic as fast as one writer can send them (the visualizer's scenes
    and plan revisions are latched and come in bursts): every one is in the bag, in order.  The
    writer keeps them all (depth 300), so a loss can only be the recorder's reader history."""
    from nav_msgs.msg import Path as PathMsg
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from bag_compare import read_bag, recorded
    bag = tmp_path / 'bag'
    proc = start_recorder(graph, bag)
    qos = QoSProfile(depth=300, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
    pub = test_node.publisher(PathMsg, '/isac/plan/path', qos)
    try:
        wait_matched(pub)
        for i in range(300):
            msg = PathMsg()
            msg.header.frame_id = 'map'
            msg.header.stamp.sec = i
            pub.publish(msg)
        _wait_until(lambda: recorded(bag, lambda tp: tp == '/isac/plan/path') >= 300, 60.0,
                    'recorder holds fewer than 300 paths')
        proc.signal(signal.SIGINT)
        assert proc.wait_exit(15) == 0
    finally:
        test_node.node.destroy_publisher(pub)
    from rclpy.serialization import deserialize_message
    _, data, _ = read_bag(bag)
    assert [deserialize_message(r, PathMsg).header.stamp.sec for r in data['/isac/plan/path']] == list(range(300))


def test_mcap_decodes_independently_with_mcap_ros2(graph, test_node, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag = tmp_path / 'bag'
    proc = start_recorder(graph, bag)
    sent, pubs = publish_all(test_node, proc, 11)
    proc.signal(signal.SIGINT)
    assert proc.wait_exit(15) == 0
    got: dict[str, list] = {}
    with open(bag / 'bag.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        stats = reader.get_summary().statistics
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            got.setdefault(channel.topic, []).append(decoded)
    assert set(got) == set(sent)
    assert stats.message_count == sum(len(v) for v in got.values())
    for topic, msgs in sent.items():
        if topic == '/clock':
            continue
        assert len(got[topic]) == len(msgs)
        for m, d in zip(msgs, got[topic]):
            assert_same(m, d, topic)
    for pub in pubs.values():
        test_node.node.destroy_publisher(pub)


def test_sigkill_loses_at_most_the_unflushed_tail_and_repairs(graph, test_node, tmp_path):
    from isac_msgs.msg import CommRates
    from isac_analysis.bag_io import BagError, _scan_mcap, check_bag as check_bag_dir, repair
    bag = tmp_path / 'bag'
    request, attached = provenance_request(tmp_path)
    proc = start_recorder(graph, bag, flush_period_s=0.2, provenance=request)
    # depth >= messages: a KEEP_LAST(10) writer overwrites unacknowledged samples in a burst
    pub = test_node.publisher(CommRates, '/isac/comm/rates', 100)
    wait_matched(pub)
    sent = [CommRates(weighted_sum_rate=float(i), slot=i, user_rates=[i, 2.0 * i]) for i in range(20)]
    for m in sent:
        pub.publish(m)
    proc.wait_for_output('first message on /isac/comm/rates', stream='stderr')
    mcap = bag / 'bag.mcap'

    def flushed() -> int:  # complete messages on disk right now (what a kill would leave)
        return len(_scan_mcap(mcap).messages) if mcap.exists() else 0
    _wait_until(lambda: flushed() == len(sent), 10, f'not all messages flushed to disk')
    graph.expected_exit['recorder'] = (-signal.SIGKILL,)
    proc.signal(signal.SIGKILL)
    assert proc.wait_exit(10) == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='not closed.*repair'):
        check_bag_dir(bag)
    out, counts = repair(bag)
    assert counts == {'/isac/comm/rates': 20}
    content = read_bag(out)
    for m, d in zip(sent, content['/isac/comm/rates'][1]):
        assert_same(m, d)
    test_node.node.destroy_publisher(pub)
    # the provenance written at the bag's start survives the kill and the repair
    from bag_records import RECORD, custom_record, mcap_records
    meta, atts = mcap_records(out)
    assert meta[RECORD] == custom_record(out) == {'flown_commit': 'c0ffee', 'seed': '7', 'namespace': '/'}
    assert atts == attached


def test_other_node_crash_and_parent_death_still_close_the_bag(graph, test_node, tmp_path):
    bag = tmp_path / 'bag'
    talker = graph.start('talker', python_cmd(HELPERS / 'crashing_talker.py'),
                         ready_nodes=['crashing_talker'], ready_topics=['/isac/comm/rates'])
    # The recorder's parent is a shell we kill: its death must stop the recorder cleanly.
    parent = graph.start('parent', ['bash', '-c', f'"{ISAC}" run isac_bringup recorder --ros-args '
                                    f'-p output:={bag} -p flush_period_s:=0.2 & wait'],
                         ros_args=False, ready_nodes=['recorder'])
    parent.wait_for_output('first message on /isac/comm/rates', stream='stderr', timeout=20)
    parent.wait_for_output('first message on /uav/flight_status', stream='stderr', timeout=20)
    graph.expected_exit['talker'] = (-signal.SIGKILL,)
    talker.signal(signal.SIGKILL)
    assert talker.wait_exit(10) == -signal.SIGKILL
    # the recorder lives on after the crash: a message sent after it reaches the bag on disk
    from isac_analysis.bag_io import _scan_mcap
    from isac_msgs.msg import CommRates
    mcap = bag / 'bag.mcap'

    def on_disk() -> int:
        return len(_scan_mcap(mcap).messages) if mcap.exists() else 0
    _wait_until(lambda: on_disk() > 0, 15, 'nothing of the talker flushed to disk')
    before = on_disk()
    after_crash = test_node.publisher(CommRates, '/isac/comm/rates', 10)
    wait_matched(after_crash)

    def sent_and_on_disk() -> bool:
        # published again on every poll: one sample may be lost to discovery of the new publisher
        # on a loaded machine; what is tested is that the recorder still records after the crash
        after_crash.publish(CommRates(weighted_sum_rate=-1.0, slot=999_999))
        return on_disk() > before
    _wait_until(sent_and_on_disk, 30, 'the recorder recorded nothing after the talker crashed')
    test_node.node.destroy_publisher(after_crash)
    # the recorder process: the shell's child (`isac run` execs the node)
    kids = subprocess.run(['pgrep', '-P', str(parent.popen.pid)], capture_output=True, text=True).stdout.split()
    assert len(kids) == 1, kids
    recorder_pid = int(kids[0])
    # SIGKILL the parent shell only (not its process group): the recorder is orphaned.
    graph.expected_exit['parent'] = (-signal.SIGKILL,)
    parent.popen.send_signal(signal.SIGKILL)
    _wait_until(lambda: (bag / 'metadata.yaml').exists(), 15, 'recorder did not close the bag '
                'after its parent died')
    # The process itself ends (not the graph cache: a participant whose goodbye is lost on a
    # loaded machine stays listed until its 20 s lease runs out; a fresh clone saw that).
    _wait_until(lambda: not _running(recorder_pid), 30, 'recorder process still running')
    content = read_bag(bag)
    assert len(content['/isac/comm/rates'][1]) >= 2
    assert content['/isac/comm/rates'][1][-1].slot == 999_999          # the one sent after the crash
    assert content['/uav/flight_status'][1][0].message == 'talker'


def test_existing_output_is_refused_with_one_line(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    out = subprocess.run([ISAC, 'run', 'isac_bringup', 'recorder', '--ros-args', '-p', f'output:={bag}'],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2
    assert 'exists already' in out.stderr and 'Traceback' not in out.stderr
    assert list(bag.iterdir()) == []


def test_empty_recording_leaves_no_bag(graph, tmp_path):
    bag = tmp_path / 'bag'
    proc = start_recorder(graph, bag, topics=['/nothing/here'], include_regex='')
    assert bag.is_dir()  # open while recording
    proc.signal(signal.SIGINT)
    graph.expected_exit['recorder'] = (1,)
    assert proc.wait_exit(15) == 1
    proc.join_output()
    assert not bag.exists()
    assert 'no messages recorded' in proc.output('stderr')
    assert parse_summary(proc.output('stdout')) == {}
