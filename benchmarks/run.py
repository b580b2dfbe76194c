"""
Every suite's benchmarks in one table: :func:`main` behind ``python -m benchmarks``.

Importing a suite registers its benchmarks in :mod:`benchmarks.registry`;
this module imports them all, the registry none (no import loop).
"""

# Imported for their @benchmark registrations.
from benchmarks import (  # noqa: F401
    campaign,
    estimation,
    memory,
    model,
    model_error,
    node,
    soak,
    startup,
)
from benchmarks.registry import BENCHMARKS, main as run_registered

__all__ = ['BENCHMARKS', 'main']


def main(argv=None) -> int:
    """Run the registered benchmarks (all, or ``--only`` some); exit status 0, 2 on bad flags."""
    return run_registered(argv)
