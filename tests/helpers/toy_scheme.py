"""A scheme from outside the product, for tests/test_schemes.py: the test declares it through the
metadata of a test-only distribution (entry point group ``isac.schemes``), never by editing the
product.  ``TOY`` is the model-free waypoint scheme started from the straight line p_I -> p_F
(the product's P0 starts from a Hermite curve); ``BROKEN`` is a plugin whose module cannot be
imported."""
from __future__ import annotations

from typing import Any

import numpy as np

from isac_planner.schemes import PlotStyle, SchemeSpec

INITIAL_LOG = 'toy initial waypoints: the straight line p_I -> p_F'


def build(scn: Any, opts: Any) -> Any:
    from isac_planner.schemes.p0 import P0Scheme

    class ToyScheme(P0Scheme):
        name = 'TOY'

        def initial(self) -> tuple[np.ndarray, str]:
            s = np.linspace(0.0, 1.0, self.P + 1)[:, None]
            return (1.0 - s) * np.asarray(self.scn.start, float) + s * np.asarray(self.scn.goal, float), INITIAL_LOG

    return ToyScheme(scn, opts)


SPEC = SchemeSpec(name='TOY', description='toy: straight-line start, waypoints', model=None, initial_state=None,
                  build=build, replan=None,
                  style=PlotStyle(colour='purple', marker='D', linestyle=':', label='toy', draw_order=5))

ENTRY_POINTS = '[isac.schemes]\nTOY = toy_scheme:SPEC\nBROKEN = toy_broken_scheme:SPEC\n'


def write_distribution(directory: Any) -> None:
    """A minimal installed distribution in ``directory`` (put it on sys.path) declaring TOY and BROKEN."""
    from pathlib import Path
    from plugin_site import write_distribution as write
    write(Path(directory), 'isac-toy-schemes', ENTRY_POINTS)
    (Path(directory) / 'toy_broken_scheme.py').write_text(
        "raise ImportError('toy_broken_scheme needs a library that is not installed')\n")
