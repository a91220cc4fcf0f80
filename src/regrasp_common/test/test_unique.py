"""The sort-based ``np.unique`` twins give numpy's results."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from regrasp_common.core.unique import unique_first_inverse, unique_keys


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(-50, 50), max_size=200))
def test_they_equal_np_unique(values: list[int]) -> None:
    keys = np.array(values, dtype=np.int64)
    assert np.array_equal(unique_keys(keys), np.unique(keys))
    distinct, first, inverse = unique_first_inverse(keys)
    expected, expected_first, expected_inverse = np.unique(keys, return_index=True, return_inverse=True)
    assert np.array_equal(distinct, expected)
    assert np.array_equal(first, expected_first)
    assert np.array_equal(inverse, expected_inverse.reshape(-1))
