"""The one error type of the project for bad input: :class:`InputError`.

Every file loader (:mod:`isac_common.files`, :mod:`isac_common.scenario`), every message
validator (:mod:`isac_common.validation`) and every resource limit (:mod:`isac_common.limits`)
raises a subclass of it, so a caller (a CLI, a node callback, a service) catches exactly one
type and prints or logs one line. ``str(exc)`` is that line: it names the source (a file
path, a topic, a request) and the field.
"""
from __future__ import annotations

__all__ = ['InputError']


class InputError(ValueError):
    """Bad input: ``source`` (file, topic, request; may be empty), ``field`` (may be empty) and
    ``detail`` (what is wrong). A ``ValueError`` so that older ``except ValueError`` callers
    keep working."""

    def __init__(self, detail: str, *, source: str = '', field: str = '') -> None:
        self.detail = str(detail)
        self.source = str(source)
        self.field = str(field)
        super().__init__(self._line())

    def _line(self) -> str:
        where = f'{self.source}: ' if self.source else ''
        what = f'field {self.field!r}: ' if self.field else ''
        return (where + what + self.detail).replace('\n', ' ')

    def with_source(self, source: str) -> 'InputError':
        """The same error naming ``source`` (a loader adds the file path to a field error)."""
        if self.source:
            return self
        new = self.__class__.__new__(self.__class__)
        new.__dict__.update(self.__dict__)
        new.source = str(source)
        ValueError.__init__(new, new._line())
        return new
