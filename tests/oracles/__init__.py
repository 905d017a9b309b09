"""Test oracles: the readable numpy references the compiled kernels of :mod:`simsensors` are tested against
(see README.md here). Imported by the tests as ``oracles`` (``tests/`` is on ``sys.path`` under pytest) and
by the benchmarks after they add ``tests/`` to ``sys.path``."""
