"""
NumPy names that differ between the pinned NumPy 2 and NumPy 1.26.

ROS 2 Jazzy runs on Ubuntu 24.04 (Noble), whose python3-numpy is 1.26: a colcon
build with rosdep's dependencies runs on it, the development venv on NumPy 2.
The code uses the names of this module where the two APIs differ.
"""

import numpy as np


def _trapezoid(numpy):
    """
    Return the trapezoid-rule integral of ``numpy``: ``trapezoid`` (NumPy >= 2), else ``trapz``.

    NumPy 2.0 renamed ``trapz`` to ``trapezoid`` and later releases removed ``trapz``;
    NumPy 1.26 has only ``trapz``. Same signature and result.
    """
    found = getattr(numpy, 'trapezoid', None)
    return found if found is not None else numpy.trapz


trapezoid = _trapezoid(np)

__all__ = ['trapezoid']
