"""Bit-for-bit equality of pipeline outputs (records, arrays, reports), for the tests."""

from __future__ import annotations

import dataclasses
import json

import numpy as np


def assert_same(a: object, b: object, where: str) -> None:
    """Assert ``a`` equals ``b`` bit for bit.

    Arrays compare element by element (NaN where NaN), records (dataclasses) field by field,
    dicts (reports) as sorted JSON; anything else with ``==`` (NaN equal to NaN).

    Args:
        a: The first value.
        b: The second value.
        where: Named in the assertion message (the field path so far).
    """
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, np.asarray(b), err_msg=where)
    elif isinstance(a, dict):
        mine = json.dumps(a, sort_keys=True, default=str)
        assert mine == json.dumps(b, sort_keys=True, default=str), where
    else:
        assert a == b or (a != a and b != b), where  # NaN == NaN here
