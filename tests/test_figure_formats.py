"""`--figure-formats` of `isac analyze` (and `isac mission`, which passes it to its analysis), on a
synthetic mission bag (tests/helpers/synthetic_bag.py):

- `png` writes every figure as PNG and nothing else of them (the CSVs and flight.gif as always);
  metrics.json `figures` lists exactly the PNGs on disk, the same list as the default run's;
- the default writes each of those figures as PNG, PDF and SVG (a PDF and an SVG that are ones:
  their magic bytes);
- `--no-figures` writes metrics.json (equal to a drawing run's but for its empty `figures`) and
  the same CSVs, no image; `isac figures OUT` then draws from those CSVs the PNGs a drawing run has;
- the list is parsed into the formats in png, pdf, svg order; a list without png, an unknown
  format or an empty list is refused (the CLI refusals: tests/test_refuse_before_start.py).
"""
from __future__ import annotations

import json

import pytest

import synthetic_bag as syn  # noqa: E402

from isac_analysis import analyze  # noqa: E402
from isac_analysis.figstyle import parse_formats  # noqa: E402


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    d = tmp_path_factory.mktemp('formats')
    path = syn.write_bag(d / 'bag', beams=True)
    syn.write_params(d)
    return path


@pytest.fixture(scope='module')
def png_run(bag, tmp_path_factory):
    """The bag analysed with ``--figure-formats png`` (two tests compare against it)."""
    out = tmp_path_factory.mktemp('png') / 'png'
    assert analyze.main([str(bag), '--out', str(out), '--quiet', '--figure-formats', 'png']) == 0
    return out


def files_of(figdir) -> dict[str, set[str]]:
    """suffix -> stems of the files in ``figdir``."""
    out: dict[str, set[str]] = {}
    for p in figdir.iterdir():
        out.setdefault(p.suffix, set()).add(p.stem)
    return out


def test_png_only_writes_png_and_data_and_the_default_all_three(bag, png_run, tmp_path):
    only, every = png_run, tmp_path / 'default'
    assert analyze.main([str(bag), '--out', str(every), '--quiet']) == 0
    png = files_of(only / 'figures')
    assert set(png) == {'.png', '.csv', '.gif'}, sorted(png)
    assert len(png['.png']) >= 5 and png['.gif'] == {'flight'}
    listed = json.loads((only / 'metrics.json').read_text())['figures']
    assert sorted(listed) == sorted(f'figures/{s}.png' for s in png['.png'])
    assert json.loads((every / 'metrics.json').read_text())['figures'] == listed
    full = files_of(every / 'figures')
    assert set(full) == {'.png', '.pdf', '.svg', '.csv', '.gif'}, sorted(full)
    assert full['.png'] == full['.pdf'] == full['.svg'] == png['.png']
    assert full['.csv'] == png['.csv']
    for stem in full['.png']:
        assert (every / 'figures' / f'{stem}.pdf').read_bytes()[:5] == b'%PDF-', stem
        assert b'<svg' in (every / 'figures' / f'{stem}.svg').read_bytes()[:2000], stem


def test_no_figures_writes_the_metrics_and_the_data_and_isac_figures_draws_them_later(bag, png_run, tmp_path):
    from isac_analysis import figures
    drawn, data = png_run, tmp_path / 'data'
    assert analyze.main([str(bag), '--out', str(data), '--quiet', '--no-figures']) == 0
    only = files_of(data / 'figures')
    assert set(only) == {'.csv'}, sorted(only)
    assert only['.csv'] == files_of(drawn / 'figures')['.csv']
    for name in only['.csv']:      # the same data, byte for byte
        assert (data / 'figures' / f'{name}.csv').read_bytes() == (drawn / 'figures' / f'{name}.csv').read_bytes(), name
    with_figs, without = (json.loads((d / 'metrics.json').read_text()) for d in (drawn, data))
    assert without['figures'] == [] and with_figs['figures']
    for m in (with_figs, without):
        m.pop('figures'), m.pop('bag'), m['provenance'].pop('analysed_at_utc')
    assert without == with_figs
    assert figures.main([str(data), '--no-animation']) == 0
    assert files_of(data / 'figures')['.png'] == files_of(drawn / 'figures')['.png']


@pytest.mark.parametrize('text,formats', [
    ('png', ('png',)), ('svg,png', ('png', 'svg')), (' PNG , pdf ', ('png', 'pdf')),
    ('pdf,png,svg,png', ('png', 'pdf', 'svg')),
])
def test_parse_formats(text, formats):
    assert parse_formats(text) == formats


@pytest.mark.parametrize('text,words', [
    ('png,jpg', ["'jpg'"]), ('pdf', ['lack png']), ('pdf,svg', ['lack png']), ('', ['empty']),
    (',', ['empty']), ('png,', ["''"]),
])
def test_parse_formats_refuses(text, words):
    with pytest.raises(ValueError) as exc:
        parse_formats(text)
    assert '\n' not in str(exc.value)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))
