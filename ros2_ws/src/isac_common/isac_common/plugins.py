"""Plugins found through Python entry points (the registries of schemes, ``isac.schemes``, and of
vehicle models, ``isac.vehicle_models``): the one reader of a group's entry points. Metadata only: no
plugin module is imported here."""
from __future__ import annotations

import importlib.metadata


def entry_points(group: str, kind: str, error: type[Exception]) -> dict[str, importlib.metadata.EntryPoint]:
    """The entry points of ``group`` by name, sorted; ``error`` (one line, ``kind`` naming what a
    plugin is: 'scheme', 'vehicle model') when two distributions declare one name differently."""
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=group):
        other = found.get(ep.name)
        if other is not None and other.value != ep.value:
            raise error(f'{kind} {ep.name!r} is declared twice (entry points {group}): '
                        f'{other.value} and {ep.value}')
        found[ep.name] = ep
    return dict(sorted(found.items()))
