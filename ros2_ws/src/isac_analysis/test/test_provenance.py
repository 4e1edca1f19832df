"""isac_analysis.provenance.compare: when the analysing code is the code that flew (hand-written
cases: other commit, the same commit clean, dirty with the same or other changes, unknown)."""
from isac_analysis.provenance import compare

A, B = 'a' * 40, 'b' * 40


def record(commit, dirty, diff='d1'):
    return {'flown_commit': commit, 'flown_dirty': dirty, 'flown_diff_sha256': diff}


def test_another_commit_differs_and_names_both():
    out, warning = compare(record(A, 'false'), B, False, 'd0')
    assert out['code_differs'] is True and (out['flown_commit'], out['analysed_commit']) == (A, B)
    assert A[:12] in warning and B[:12] in warning


def test_same_commit_clean_or_same_changes_is_the_same_code():
    assert compare(record(A, 'false'), A, False, 'd0') == (compare(record(A, 'false'), A, False, 'd0')[0], None)
    out, warning = compare(record(A, 'true', 'd1'), A, True, 'd1')
    assert out['code_differs'] is False and warning is None


def test_same_commit_other_changes_differ():
    out, warning = compare(record(A, 'true', 'd1'), A, True, 'd2')
    assert out['code_differs'] is True and 'other uncommitted changes' in warning
    out, _ = compare(record(A, 'false', 'd0'), A, True, 'd2')   # only the analysing tree is dirty
    assert out['code_differs'] is True


def test_unknown_is_null_not_a_verdict():
    out, warning = compare(None, A, False, 'd0')
    assert out['code_differs'] is None and out['flown_commit'] is None and warning is None
    out, warning = compare(record(A, 'true', 'unknown'), A, True, 'd1')
    assert out['code_differs'] is None and 'unknown' in warning
