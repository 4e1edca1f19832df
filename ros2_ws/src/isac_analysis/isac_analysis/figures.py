"""`isac figures OUT [--style paper] [--into DIR]`: redraw every figure of an analysed mission
from its CSVs alone (OUT/figures/*.csv, written by `isac analyze` and `isac mission`); the
bag is not read and may be gone. The same drawing as the analysis (isac_analysis.plots):
PNG (300 dpi), PDF (Type 42 fonts) and SVG of each figure, and flight.gif.

``--style paper``: no titles (the paper's caption says it), widths one column (3.5 in) or,
for the beam map, two columns (7.16 in). Written over the figures in ``OUT/figures`` unless
``--into DIR``.

Exit codes: 0 done, 2 bad input (OUT missing or holding no figure data), 1 not written.
"""
from __future__ import annotations

import sys
from pathlib import Path

from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, ArgumentParser, fail

from .figure_data import NOTES


def figures_dir(out: Path) -> Path:
    """``OUT/figures`` of a mission output directory, or OUT itself if it holds the figure CSVs."""
    return out if (out / NOTES).is_file() else out / 'figures'


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog='isac figures', description=__doc__.split('\n\n')[0] + (
        '\nExit codes: 0 done, 2 bad input (OUT missing or without figure data), 1 not written.'))
    ap.add_argument('out', type=Path, metavar='OUT',
                    help='a mission output directory (holding figures/*.csv) or its figures/ directory')
    from .figstyle import STYLES
    ap.add_argument('--style', choices=STYLES, default='default',
                    help='paper: no titles, one-column (3.5 in) or two-column (7.16 in) widths')
    ap.add_argument('--into', type=Path, default=None, metavar='DIR',
                    help='write the figures here (default: OUT/figures)')
    ap.add_argument('--no-animation', action='store_true', help='skip flight.gif')
    args = ap.parse_args(argv)
    if not args.out.exists():
        return fail('isac figures', f'{args.out} does not exist', USAGE_ERROR)
    figdir = figures_dir(args.out)
    if not (figdir / NOTES).is_file():
        return fail('isac figures', f'{args.out} holds no figure data ({figdir / NOTES} missing): '
                    f'analyse its bag first (isac analyze BAG --force redoes an older analysis)', USAGE_ERROR)
    from .plots import make_figures
    warnings: list[str] = []
    try:
        if args.into is not None:
            args.into.mkdir(parents=True, exist_ok=True)
        made = make_figures(figdir, args.style, animate=not args.no_animation, warnings=warnings,
                            into=args.into)
    except OSError as exc:
        return fail('isac figures', str(exc), RUNTIME_ERROR)
    for w in warnings:
        print(f'warning: {w}', file=sys.stderr)
    pngs = [p for p in made if p.suffix == '.png']
    print(f'wrote {len(pngs)} figures (PNG, PDF, SVG){" and flight.gif" if any(p.suffix == ".gif" for p in made) else ""}'
          f' in {args.into or figdir} ({args.style} style), from the CSVs in {figdir}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
