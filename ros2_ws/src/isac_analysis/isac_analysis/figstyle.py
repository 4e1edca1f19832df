"""The figures' one style (the one home of it): every figure of the project -- mission,
compare, sweep, study, the beam map and the animation -- is drawn under :func:`style` and
written by :func:`save`.

Okabe-Ito colour-blind-safe palette with a marker per series, 8 pt text, constrained layout, one column of a two-column
paper wide (3.5 in; the beam map two columns, 7.16 in), written by :func:`save` as PNG
(300 dpi), PDF and SVG with TrueType (Type 42) fonts in the PDF (no Type 3: journals'
checkers refuse them) and text kept as text in the SVG; heat maps are rasterized inside the
PDF and SVG (at 300 dpi). ``style('paper')`` draws the same figures without titles (the
caption is the paper's); panel labels that say which instant a panel shows stay.
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import matplotlib

matplotlib.use('Agg')  # headless: set before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402

# Okabe & Ito (2008): distinguishable with every common colour-vision deficiency
PALETTE = {'black': '#000000', 'orange': '#E69F00', 'sky': '#56B4E9', 'green': '#009E73',
           'yellow': '#F0E442', 'blue': '#0072B2', 'vermillion': '#D55E00', 'purple': '#CC79A7'}
COLUMN_W = 3.5          # in: one column of a two-column paper (IEEE)
TWO_COLUMN_W = 7.16     # in: both columns
FORMATS = ('png', 'pdf', 'svg')
DPI = 300               # PNG, and the rasterized heat maps inside PDF/SVG
STYLES = ('default', 'paper')
ACTUAL, PLANNED, LIMIT = PALETTE['blue'], PALETTE['orange'], PALETTE['vermillion']
FONTS = {'pdf.fonttype': 42, 'ps.fonttype': 42,   # TrueType in PDF/PS, never Type 3
         'svg.fonttype': 'none'}                   # SVG text stays text
STYLE = {'font.size': 8, 'axes.titlesize': 8, 'axes.labelsize': 8, 'legend.fontsize': 7,
         'xtick.labelsize': 7, 'ytick.labelsize': 7, 'lines.linewidth': 1.0, 'lines.markersize': 3.5,
         'axes.grid': True, 'grid.alpha': 0.3, 'figure.constrained_layout.use': True,
         'savefig.dpi': DPI, **FONTS}   # constrained layout: one draw per file (a tight bbox draws twice)
_current = ['default']


@contextmanager
def style(name: str | None = None) -> Iterator[None]:
    """The figures' rcParams; under ``'paper'`` :func:`set_title`/:func:`suptitle` draw nothing.
    Without a name, the style in force (``default`` outside any)."""
    name = _current[0] if name is None else name
    if name not in STYLES:
        raise ValueError(f'unknown figure style {name!r} (one of {", ".join(STYLES)})')
    before = _current[0]
    _current[0] = name
    try:
        with plt.rc_context(STYLE):
            yield
    finally:
        _current[0] = before


def _scheme_spec(name: Any) -> Any:
    """The spec of an installed scheme, or None (a run of a scheme not installed here, or whose plugin
    fails to load, is still drawn: in a look of its own)."""
    from isac_planner import schemes
    try:
        return schemes.get(name) if isinstance(name, str) else None
    except schemes.SchemeError:
        return None


def scheme_style(name: Any) -> tuple[str, str, str] | None:
    """(colour, marker, line style) of scheme ``name`` from its spec's plot style (a colour named
    there is one of :data:`PALETTE`), or None for a scheme not installed."""
    spec = _scheme_spec(name)
    if spec is None:
        return None
    st = spec.style
    return PALETTE.get(st.colour, st.colour), st.marker, st.linestyle


def scheme_label(name: Any) -> str:
    """The legend label of scheme ``name`` (its spec's; the name itself if not installed)."""
    spec = _scheme_spec(name)
    return spec.style.label if spec is not None else str(name)


def scheme_draw_order(name: Any, missing: int = 1000) -> int:
    """Where a run of scheme ``name`` is drawn in a comparison: lower first (at the bottom)."""
    spec = _scheme_spec(name)
    return spec.style.draw_order if spec is not None else missing


def titled() -> bool:
    """Whether the current style draws titles (not under ``paper``)."""
    return _current[0] != 'paper'


def set_title(ax: Any, text: str, **kw: Any) -> None:
    if titled():
        ax.set_title(text, **kw)


def suptitle(fig: Any, text: str, **kw: Any) -> None:
    if titled():
        fig.suptitle(text, **kw)


def parse_formats(text: str) -> tuple[str, ...]:
    """The figure formats of a comma-separated list (``--figure-formats``), a subset of
    :data:`FORMATS` that holds ``png`` (metrics.json ``figures`` and the README name the PNGs),
    in :data:`FORMATS` order; ValueError with a one-line message otherwise."""
    names = [t.strip().lower() for t in text.split(',')]
    if not any(names):
        raise ValueError(f'an empty list of figure formats; name some of {",".join(FORMATS)}')
    unknown = [n for n in names if n not in FORMATS]
    if unknown:
        raise ValueError(f'unknown figure format {unknown[0]!r} (a comma-separated subset of '
                         f'{",".join(FORMATS)})')
    if 'png' not in names:
        raise ValueError(f'figure formats {text!r} lack png: every figure is written as PNG '
                         f'(metrics.json lists the PNGs), e.g. png,{",".join(names)}')
    return tuple(f for f in FORMATS if f in names)


def add_formats_argument(parser: Any, what: str = 'figure formats') -> None:
    """``--figure-formats LIST`` (:func:`parse_formats`; default all of :data:`FORMATS`) on an
    ``isac`` parser: the one declaration ``isac analyze`` and ``isac mission`` share."""
    from isac_common.cliargs import checked
    parser.add_argument('--figure-formats', type=checked(parse_formats), default=FORMATS, metavar='LIST',
                        help=f'{what}: comma-separated subset of {",".join(FORMATS)} holding png '
                             f'(default: {",".join(FORMATS)})')


def add_no_figures_argument(parser: Any) -> None:
    """``--no-figures``: metrics.json and the figures' CSV data, no drawing (``isac figures OUT`` later)."""
    parser.add_argument('--no-figures', action='store_true',
                        help="metrics.json and the figures' CSV data only, nothing drawn "
                             "(about 70 %% of an analysis' CPU); isac figures OUT draws them later")


def save(fig: Any, path: Path, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """``path`` (.png) and, of ``formats`` (default all: :data:`FORMATS`), its .pdf and .svg
    (Type 42 fonts, 300 dpi); closes ``fig``; returns the files written (the PNG first)."""
    out = []
    path.parent.mkdir(parents=True, exist_ok=True)
    with plt.rc_context(FONTS):   # also for callers drawing outside style()
        for ext in (f for f in FORMATS if f in formats):
            p = path.with_suffix('.' + ext)
            fig.savefig(p, dpi=DPI)
            out.append(p)
    plt.close(fig)
    return out
