"""The NumPy names that differ between NumPy 2 and Noble's NumPy 1.26 (numpy_compat)."""

import types

from aerostate_ros import numpy_compat
from aerostate_ros.numpy_compat import trapezoid
import numpy as np


def test_trapezoid_is_the_trapezoid_rule():
    x = np.array([0.0, 0.5, 2.0, 3.0])
    y = x ** 2
    by_hand = sum(0.5 * (y[i] + y[i + 1]) * (x[i + 1] - x[i]) for i in range(3))
    assert trapezoid(y, x) == by_hand
    assert trapezoid(np.ones(5), dx=0.25) == 1.0


def test_trapezoid_is_numpys_own_under_either_name():
    # the installed NumPy's: trapezoid (NumPy >= 2) or trapz (1.26, which has no trapezoid)
    own = getattr(np, 'trapezoid', None) or getattr(np, 'trapz')
    assert trapezoid is own
    # and the choice, for the API this NumPy does not have
    assert numpy_compat._trapezoid(types.SimpleNamespace(trapz=np.cumsum)) is np.cumsum
    assert numpy_compat._trapezoid(
        types.SimpleNamespace(trapezoid=np.sum, trapz=np.cumsum)) is np.sum
