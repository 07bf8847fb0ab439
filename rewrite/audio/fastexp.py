"""A vectorised float32 exp for the scoring kernels of both acoustic models (numba).

numpy's float32 exp takes ~3 ns an element on the machines measured (no SIMD path used) and was
a third of senone scoring; :func:`exp_into` takes ~1 ns: Cephes' single-precision ``expf``
polynomial (relative error under 3e-7) after ``2^k`` range reduction, the power of two added to
the result's exponent bits, in loops LLVM vectorises
(docs/decisions/alignment-2026-12-17-sphinx-path-speed.md).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=True, inline="always")
def exp_parts(v: float) -> tuple[float, int]:  # pragma: no cover - compiled
    """``exp(v)`` for a float32 ``v`` at most 0, in two parts: ``exp(r)`` with ``|r| <= ln(2)/2``,
    and the int32 to add to its bits (``k << 23``: times ``2^k``). Arguments below -87 are
    taken as -87 (``exp(-87)``, ~1e-38, is near the smallest normal float32 and adds nothing to a
    mixture). The caller adds the second part to a float32 array's bits in a separate loop
    (:func:`exp_into`), which keeps both loops vectorised."""
    a = max(v, np.float32(-87.0))
    kf = np.floor(a * np.float32(1.4426950408889634) + np.float32(0.5))
    r = a - kf * np.float32(0.693359375) + kf * np.float32(2.12194440e-4)
    p = np.float32(1.9875691500e-4)
    p = p * r + np.float32(1.3981999507e-3)
    p = p * r + np.float32(8.3334519073e-3)
    p = p * r + np.float32(4.1665795894e-2)
    p = p * r + np.float32(1.6666665459e-1)
    p = p * r + np.float32(5.0000001201e-1)
    return p * r * r + r + np.float32(1.0), np.int32(kf) << 23


@numba.njit(cache=True, fastmath=True, inline="always")
def exp_into(v: np.ndarray, out: np.ndarray, shift: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out[:n] = exp(v)`` (:func:`exp_parts`) for the float32 ``v`` (``n = v.size``; ``shift``: int32
    scratch of at least ``n``); ``out`` must not overlap ``v`` (LLVM then cannot vectorise)."""
    n = v.size
    for i in range(n):
        out[i], shift[i] = exp_parts(v[i])
    bits = out[:n].view(np.int32)
    for i in range(n):
        bits[i] += shift[i]


@numba.njit(cache=True, fastmath=True, inline="always")
def exp_below_max(v: np.ndarray, out: np.ndarray, diff: np.ndarray, shift: np.ndarray) -> tuple[float, float]:  # pragma: no cover - compiled
    """``out[:n] = exp(v - max(v))`` (:func:`exp_into`; ``out`` may be ``v``; ``diff``, float32, and
    ``shift``, int32: scratch of at least ``n = v.size``); returns ``max(v)`` and the sum of ``out``:
    the log-sum-exp of ``v`` is ``log(sum) + max``, its softmax ``out / sum``."""
    n = v.size
    top = v[0]
    for i in range(1, n):
        top = max(top, v[i])
    for i in range(n):
        diff[i] = v[i] - top
    exp_into(diff[:n], out, shift)
    total = np.float32(0.0)
    for i in range(n):
        total += out[i]
    return top, total
