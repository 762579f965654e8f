"""The shared argument checks name the argument and raise the caller's error class."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.numerics.arrays import finite_matrix, finite_vector


class OwnError(ValueError):
    pass


def test_matrix_reads_scalars_and_checks_shape_and_finiteness():
    assert finite_matrix("A", 2.0).shape == (1, 1)
    assert finite_matrix("A", [[1, 2], [3, 4]], 2, 2).dtype == float
    for bad, message in (([[1, 2]], "A: expected 2 rows"), ([[1], [2]], None), ([1, 2, 3], "A: expected a 2-D"),
                         ([[np.nan, 1], [0, 1]], "A: expected finite entries, got 1 non-finite"),
                         ("abc", "A: expected a 2-D array of numbers")):
        with pytest.raises(OwnError, match=message or "^A:"):
            finite_matrix("A", bad, 2, 2, error=OwnError)


def test_vector_accepts_rows_and_columns_and_refuses_other_shapes():
    assert finite_vector("w", [[1.0], [2.0]], 2).shape == (2,)
    assert finite_vector("w", 3.0, 1).shape == (1,)
    with pytest.raises(OwnError, match="^w: expected a vector of 3 entries, got shape \\(2, 2\\)"):
        finite_vector("w", np.ones((2, 2)), 3, error=OwnError)
    with pytest.raises(OwnError, match="^w: expected finite entries"):
        finite_vector("w", [1.0, np.inf], 2, error=OwnError)
