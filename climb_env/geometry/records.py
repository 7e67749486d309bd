"""Named records of arrays for the numba kernels, and their check at a kernel's entry point.

A record is a `typing.NamedTuple` of arrays and scalars: numba takes one as a single argument,
reads its fields by name, and (unlike nested tuples) passes a flat one to `parallel=True`
kernels. Its class lists each field's kind in `SPEC` so that a record built by hand with a
field of the wrong dtype or rank fails in Python, naming the field, before numba sees it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

#: A field's kind: a numpy dtype and a rank (an array), or `int` / `float` (a scalar).
FieldKind = tuple[type, int] | type


def check_record(record: NamedTuple, name: str, **rows: int) -> None:
    """ValueError naming `name.field` if a field of `record` is not of the kind its class's `SPEC`
    gives (dtype and rank; C-contiguous for arrays), or if an array field listed in the class's
    `ROWS` (field -> a key of `rows`) has another first dimension than `rows[key]`."""
    spec: dict[str, Any] = type(record).SPEC
    for field, kind in spec.items():
        value = getattr(record, field)
        if isinstance(kind, tuple):
            dtype, ndim = kind
            if not isinstance(value, np.ndarray) or value.dtype != dtype or value.ndim != ndim:
                got = (f"{value.dtype} array of rank {value.ndim}" if isinstance(value, np.ndarray)
                       else type(value).__name__)
                raise ValueError(f"{name}.{field} must be a {np.dtype(dtype)} array of rank {ndim}, got {got}")
            if not value.flags.c_contiguous:
                raise ValueError(f"{name}.{field} must be C-contiguous")
        elif isinstance(value, bool) or not isinstance(value, (kind, np.integer) if kind is int else kind):
            raise ValueError(f"{name}.{field} must be {kind.__name__}, got {type(value).__name__}")
    for field, key in getattr(type(record), "ROWS", {}).items():
        if key in rows and getattr(record, field).shape[0] != rows[key]:
            raise ValueError(f"{name}.{field} has {getattr(record, field).shape[0]} rows, not {key} = {rows[key]}")
