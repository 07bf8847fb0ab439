"""Temporal smoothing of landmark tracks: the one-euro filter, run forwards and backwards.

The one-euro filter (Casiez, Roussel & Vogel, CHI 2012) is a first-order low-pass filter whose
cutoff rises with the signal's speed: ``cutoff = min_cutoff + beta * |speed|``. A still head gets
a low cutoff (jitter removed); moving lips get a high one (little lag). A causal filter still lags
by its time constant, so for whole videos :func:`one_euro_zero_phase` averages a forward and a
backward pass, whose lags are equal and opposite: the result has no lag to first order.

The head and the lips get different settings (:data:`HEAD`, :data:`MOUTH`): the lips are
smoothed in reference space, after M has removed the head's motion, so a nod does not count as
lip speed and a quick lip closure is not flattened by the head's heavier smoothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

@dataclass(frozen=True)
class OneEuro:
    """Parameters of a one-euro filter.

    Attributes
    ----------
    min_cutoff : float
        Cutoff (Hz) of a still signal.
    beta : float
        Cutoff increase (Hz) per unit of speed (per inter-ocular distance per second).
    derivative_cutoff : float
        Cutoff (Hz) of the low-pass on the speed estimate that drives the adaptive cutoff.
    """

    min_cutoff: float
    beta: float
    derivative_cutoff: float


HEAD = OneEuro(min_cutoff=1.0, beta=8.0, derivative_cutoff=1.0)
"""For the head (every point but the lips, in image pixels): heads move slowly, and M must be
steady; halves the frame-to-frame jitter of M on a still head (see ``docs/face.md``)."""

MOUTH = OneEuro(min_cutoff=4.0, beta=50.0, derivative_cutoff=8.0)
"""For the lips (in reference space, after M): they move fast and briefly (a /P B M/ closure
lasts two or three frames), and the mesh's lip points are precise, so only light smoothing that
keeps closures shut (see ``docs/face.md``)."""


def _alpha(cutoff_hz: np.ndarray | float, rate: float) -> np.ndarray | float:
    tau = 1.0 / (2 * math.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau * rate)


def one_euro(signal: np.ndarray, rate: float, params: OneEuro = HEAD, *, unit: np.ndarray | float = 1.0,
             vector: bool = False) -> np.ndarray:
    """Causal one-euro filter along axis 0.

    Parameters
    ----------
    signal : ndarray, shape (N, ...)
        Samples at ``rate`` Hz.
    rate : float
        Sampling rate (frames per second).
    params : OneEuro
        Filter parameters.
    unit : float or ndarray, shape (N,)
        Speeds are divided by this before they raise the cutoff (e.g. the face's inter-ocular
        distance in pixels), so ``params.beta`` does not depend on the face's size in the image.
    vector : bool
        When True the last axis holds the coordinates of a point, and its speed is the norm over
        that axis (the same cutoff for x and y, so smoothing does not depend on direction).

    Returns
    -------
    ndarray, same shape as ``signal``, float64
    """
    x = np.asarray(signal, np.float64)
    out = np.empty_like(x)
    if len(x) == 0:
        return out
    units = np.broadcast_to(np.asarray(unit, np.float64), (len(x),))
    a_d = _alpha(params.derivative_cutoff, rate)
    estimate = x[0].copy()
    speed = np.zeros_like(estimate)
    out[0] = estimate
    for i in range(1, len(x)):
        raw_speed = (x[i] - estimate) * rate / units[i]
        speed = a_d * raw_speed + (1 - a_d) * speed
        magnitude = np.linalg.norm(speed, axis=-1, keepdims=True) if vector else np.abs(speed)
        a = _alpha(params.min_cutoff + params.beta * magnitude, rate)
        estimate = a * x[i] + (1 - a) * estimate
        out[i] = estimate
    return out


def one_euro_zero_phase(signal: np.ndarray, rate: float, params: OneEuro = HEAD, *,
                        unit: np.ndarray | float = 1.0, vector: bool = False) -> np.ndarray:
    """Mean of a forward and a backward :func:`one_euro` pass: smooth, with no lag."""
    unit_array = np.asarray(unit, np.float64)
    backward_unit = unit_array[::-1] if unit_array.ndim else unit_array
    forward = one_euro(signal, rate, params, unit=unit_array, vector=vector)
    backward = one_euro(np.asarray(signal)[::-1], rate, params, unit=backward_unit, vector=vector)[::-1]
    return (forward + backward) / 2


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of each run of consecutive True values in a boolean array."""
    padded = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def smooth_runs(signal: np.ndarray, usable: np.ndarray, rate: float, params: OneEuro | None = HEAD, *,
                unit: np.ndarray | float = 1.0, vector: bool = False, zero_phase: bool = True) -> np.ndarray:
    """One-euro smoothing of each run of usable frames separately.

    Smoothing never mixes frames across a gap or a shot cut; unusable frames are left as they
    are. A per-frame ``unit`` array is split with the signal. ``params=None`` returns a copy
    unsmoothed; ``zero_phase=False`` runs the causal filter alone (to measure its lag).
    """
    out = np.array(signal, np.float64, copy=True)
    if params is None:
        return out
    unit_array = np.asarray(unit, np.float64)
    smoother = one_euro_zero_phase if zero_phase else one_euro
    for start, stop in runs(usable):
        piece_unit = unit_array[start:stop] if unit_array.ndim else unit_array
        out[start:stop] = smoother(out[start:stop], rate, params, unit=piece_unit, vector=vector)
    return out
