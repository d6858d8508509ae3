"""The one read-only array helper of the baselines."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import hinf, kalman_designs, mcv, multirate
from baselines.arrays import freeze, readonly


def test_readonly_is_a_float_copy_that_cannot_be_written():
    src = np.array([[1, 2], [3, 4]])
    out = readonly(src)
    assert out.dtype == np.float64 and not out.flags.writeable
    src[0, 0] = 9
    np.testing.assert_array_equal(out, [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ValueError, match="read-only"):
        out[0, 0] = 0.0


def test_freeze_works_in_place():
    a, b = np.zeros(2), np.ones((2, 2))
    freeze(a, b)
    assert not a.flags.writeable and not b.flags.writeable


@pytest.mark.parametrize("module", [hinf, mcv, multirate, kalman_designs])
def test_modules_share_the_one_helper(module):
    assert not hasattr(module, "_readonly") and not hasattr(module, "_frozen")
