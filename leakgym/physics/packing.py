"""Named columns of the flat float64 tables the compiled kernel reads, from one field list.

The kernel reads its parameters from plain float64 vectors (one drum row, the model
vector), by column. Each table's columns are declared once, as an ordered tuple of field
names; :func:`column_indices` numbers that tuple's columns, which the module-level integer
constants the kernel indexes with are written out as (numba freezes module-level ints into
the compiled code, so naming a column costs nothing; a test checks each constant against
:func:`column_indices`), and :func:`pack` writes a mapping of the same names into a vector.
So the packing and the indices cannot disagree: both follow the tuple.
"""

from __future__ import annotations

import numpy as np


def column_indices(prefix: str, names, widths=None) -> dict[str, int]:
    """``{f"{prefix}_{NAME}": first column}`` of each field of ``names``, in order.

    ``widths`` maps the fields that span more than one column to their width.
    """
    widths = widths or {}
    out, column = {}, 0
    for name in names:
        out[f"{prefix}_{name.upper()}"] = column
        column += widths.get(name, 1)
    out[f"{prefix}_SIZE"] = column
    return out


def pack(names, values: dict, widths=None) -> np.ndarray:
    """The float64 vector holding ``values[name]`` in each field's columns (order ``names``).

    Raises ``KeyError`` naming the fields missing from, or not in, ``names``.
    """
    widths = widths or {}
    missing = [n for n in names if n not in values]
    unknown = [n for n in values if n not in names]
    if missing or unknown:
        raise KeyError(f"packed fields missing: {missing}, unknown: {unknown}")
    parts = [np.broadcast_to(np.asarray(values[n], dtype=np.float64), (widths.get(n, 1),)) for n in names]
    return np.concatenate(parts)
