"""The suite's own helpers fail where numpy's assertions do."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import AllClose


@pytest.mark.parametrize(
    ("actual", "desired", "rtol", "atol", "passes"),
    [
        ([1.0, 2.0], [1.0, 2.0 + 1e-9], 1e-7, 0.0, True),
        ([1.0, 2.0], [1.0, 2.1], 1e-7, 0.0, False),
        ([1.0, 2.0], [1.0, 2.1], 0.0, 0.2, True),
        ([np.nan, np.inf, -np.inf], [np.nan, np.inf, -np.inf], 1e-7, 0.0, True),
        ([np.inf], [-np.inf], 1e-7, 0.0, False),
        ([np.inf], [1e308], 1.0, 1.0, False),
        ([np.nan], [0.0], 1e-7, 1.0, False),
        ([0.0], [np.nan], 1e-7, 1.0, False),
        ([3.0, 3.0], 3.0, 1e-7, 0.0, True),  # a scalar desired broadcasts, as numpy's does
    ],
)
def test_all_close_agrees_with_numpy(actual, desired, rtol, atol, passes):
    def numpy_passes():
        try:
            np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol)
        except AssertionError:
            return False
        return True

    assert numpy_passes() == passes
    close = AllClose()
    close.add(np.zeros(3), np.zeros(3), err_msg="first")  # passes, and comes first
    close.add(actual, desired, rtol=rtol, atol=atol, err_msg="the one")
    if passes:
        close.check()
    else:
        with pytest.raises(AssertionError, match="the one"):
            close.check()
