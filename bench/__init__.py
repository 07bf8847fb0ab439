"""Benchmarks of video-rewrite, run from the repository root as ``python -m bench.<name>``.

Each writes its figures to ``bench/results/<name>.json`` (:mod:`bench.common`); ``python -m
bench.tables`` makes the summary table of docs/BENCHMARKS.md from those files. Needs the
``[bench]`` extra and, for most, the GRID corpus (``REWRITE_GRID_DIR``).

Importing the package first (``-m bench.X`` does) sets what every benchmark needs: one BLAS /
OpenMP / numba thread unless told otherwise, so figures of different runs compare (only while
numpy is not loaded yet, when it still takes effect: a test importing a helper such as
``bench.degrade`` keeps its own threads); and ``tests/`` importable, because the service
benchmarks drive the same real-service harness as the tests (``tests/test_service_harness.py``),
and ``tests/`` is not a package.
"""

import os
import sys
from pathlib import Path

if "numpy" not in sys.modules:
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

_TESTS = str(Path(__file__).resolve().parents[1] / "tests")
if _TESTS not in sys.path:
    sys.path.append(_TESTS)
