"""Tracker settings overridden from the command line (`--setting NAME=VALUE`).

A benchmark study changes one setting and runs the pipeline over several segmentation seeds.
`bench.tracker_compare` builds the tracker's settings itself; `bench.run` goes through Track
Forward, whose operator builds them from its own options, so there the overrides are put in
the operator's place for the run (`installed`). The settings stay the tracker's own dataclass,
so they reach the tracker's second process as they are.
"""

import contextlib

from contour_mocap.core.errors import InputError


def parsed(cls, items):
    """{name: value} of the `NAME=VALUE` strings `items` that are fields of the settings class
    `cls`, each value read as its default's type; an item without '=' is an InputError."""
    defaults = cls()
    values = {}
    for item in items:
        name, equals, text = item.partition("=")
        if not equals:
            raise InputError(f"a setting is NAME=VALUE, got {item!r}")
        if hasattr(defaults, name):
            kind = type(getattr(defaults, name))
            values[name] = text.lower() in ("1", "true", "yes") if kind is bool else kind(text)
    return values


def unknown(classes, items):
    """The setting names among `items` that none of the settings `classes` has."""
    return [name for name in (item.partition("=")[0] for item in items)
            if not any(hasattr(cls(), name) for cls in classes)]


class _WithOverrides:
    """Stands in for a settings class: builds it with `values` applied over the caller's
    arguments, and reads its class attributes (the defaults) through."""

    def __init__(self, cls, values):
        self._cls, self._values = cls, values

    def __call__(self, **arguments):
        return self._cls(**{**arguments, **self._values})

    def __getattr__(self, name):
        return getattr(self._cls, name)


@contextlib.contextmanager
def installed(module, name, values):
    """`module.name` (a settings class the module builds its settings with) with `values`
    applied to every instance it builds, until the block ends; nothing changes for no values."""
    if not values:
        yield
        return
    original = getattr(module, name)
    setattr(module, name, _WithOverrides(original, values))
    try:
        yield
    finally:
        setattr(module, name, original)
