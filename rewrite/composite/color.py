"""Illumination matching: make the pasted mouth as bright and as coloured as the face around it.

The mouth images come from other moments (often other videos) than the background frame, so their
light differs a little, and a feathered edge alone would show a soft but visible seam. The fix is a
smooth, per-channel *gain field*: on the ring where mask and background overlap (the feathered edge)
the ratio of the background's local mean colour to the mouth image's is measured, and that ratio is
spread smoothly over the whole mouth image (normalised convolution, a cheap stand-in for
gradient-domain blending's membrane). Multiplying by a gain, rather than adding an offset, treats
the difference as illumination: dark mouth interiors stay dark.

Everything is computed in mouth-image pixels, where the face is pose-normalised, so the gain field of
consecutive frames lines up and can be smoothed over time (:class:`GainSmoother`), which keeps
changes of the mouth image from showing as flicker.
"""

from __future__ import annotations

import cv2
import numpy as np

# The gain is measured and spread at this fraction of the mouth-image size (it is smooth anyway).
_SCALE = 0.25
# Spread of the gain field, in (downscaled) pixels relative to the mouth-image width.
_SPREAD = 0.12
# The ring's overall ratio per channel is the light and white balance of the mouth image's recording
# against the background's: footage from another session can differ by a factor of two in a channel
# (measured: 1.8 in blue between two GRID sessions of the bundled sample), so its range is wide.
GLOBAL_GAIN_RANGE = (0.4, 2.5)
# Local variation around that ratio is shading (a cheek turned to the light). Larger local ratios mean
# something other than light (a shadow edge, a bad track): clipped.
LOCAL_GAIN_RANGE = (0.75, 1.33)


def ring_weight(alpha: np.ndarray) -> np.ndarray:
    """Where to compare colours: the feathered edge, ``4 a (1 - a)`` (1 mid-edge, 0 elsewhere)."""
    ring = 1.0 - alpha  # in place, one temporary: the same values (the factor 4 is exact)
    ring *= alpha
    ring *= 4.0
    return ring


def gain_field(mouth: np.ndarray, background: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Per-pixel, per-channel gain ``float32[H, W, C]`` that matches ``mouth`` to ``background``.

    Parameters
    ----------
    mouth, background : uint8 or float [H, W, C]
        The mouth image and the background frame resampled into the same mouth-image pixels.
    alpha : float32[H, W]
        The feathered mask; its soft edge is the ring on which the two are compared.

    Returns
    -------
    numpy.ndarray
        Gains at the mouth-image size: the ring's overall ratio (within :data:`GLOBAL_GAIN_RANGE`)
        times a smooth local correction (within :data:`LOCAL_GAIN_RANGE`); ones where there is no ring.
    """
    return full_size(coarse_gain_field(mouth, background, alpha), alpha.shape)


def coarse_gain_field(mouth: np.ndarray, background: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """:func:`gain_field` at the size it is measured at, :data:`_SCALE` of the mouth image's
    (:func:`full_size` brings it to the mouth image's). The render smooths it over frames at this
    size: 1/16 of the pixels, and the resize is linear, so smoothing first is the same field."""
    height, width = alpha.shape
    small = (max(4, int(round(width * _SCALE))), max(4, int(round(height * _SCALE))))
    ring = cv2.resize(ring_weight(alpha), small, interpolation=cv2.INTER_AREA)
    m = cv2.resize(mouth.astype(np.float32, copy=False), small, interpolation=cv2.INTER_AREA)
    b = cv2.resize(background.astype(np.float32), small, interpolation=cv2.INTER_AREA)
    sigma = max(1.0, _SPREAD * small[0])
    blur = lambda a: cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)  # noqa: E731
    weight = blur(ring)[..., None]
    b_ring, m_ring = b * ring[..., None], m * ring[..., None]
    num = blur(b_ring)
    den = blur(m_ring)
    # Far from the ring the local estimate fades into the ring's global ratio.
    total = float(ring.sum())
    if total <= 1e-6:
        return np.ones((small[1], small[0], mouth.shape[2]), np.float32)
    global_ratio = b_ring.sum(axis=(0, 1)) / np.maximum(m_ring.sum(axis=(0, 1)), 1e-3)
    global_ratio = np.clip(global_ratio, *GLOBAL_GAIN_RANGE)
    confidence = np.clip(weight / (weight.max() + 1e-6) * 4.0, 0.0, 1.0)
    local = np.clip((num + 1.0) / (den + 1.0) / global_ratio, *LOCAL_GAIN_RANGE)
    return (global_ratio * (confidence * local + (1.0 - confidence))).astype(np.float32)


def full_size(gain: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A :func:`coarse_gain_field` at ``shape`` (H, W), bilinearly."""
    return cv2.resize(gain, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


JUMP = 0.08
"""Change of a channel's median log-gain from one frame to the next (8 %) beyond which the mouth
image has changed its light (a clip from another recording): the smoother then follows at once."""


class GainSmoother:
    """Exponential smoothing of successive gain fields (all in the same mouth-image pixels).

    ``rate`` is the weight of the newest field: 1 follows every frame exactly, smaller values trade
    a little lag for less flicker. A field whose overall level differs from the smoothed one by more
    than ``jump`` (in any channel, as a log ratio of medians) is taken as it is: the mouth image now
    comes from other light, and a lagging gain would tint it for several frames. ``reset()`` forgets
    the history (after a frame without a face).
    """

    def __init__(self, rate: float = 0.5, jump: float = JUMP):
        if not 0.0 < rate <= 1.0:
            raise ValueError("rate must be in (0, 1]")
        self.rate = rate
        self.jump = jump
        self._state: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the history: the next field is taken as it is."""
        self._state = None

    def __call__(self, gain: np.ndarray) -> np.ndarray:
        if self._state is None or self._state.shape != gain.shape or self._jumped(gain):
            self._state = gain.copy()
        else:
            self._state += self.rate * (gain - self._state)
        return self._state

    def _jumped(self, gain: np.ndarray) -> bool:
        level, state = _channel_medians(gain), _channel_medians(self._state)
        return bool(np.max(np.abs(np.log(level / state))) > self.jump)


def _channel_medians(field: np.ndarray) -> np.ndarray:
    """``np.median(field, axis=(0, 1))`` per channel, by one partition of the middle elements: the
    same values at a fraction of ``np.median``'s per-call cost, which the render pays twice a frame."""
    flat = field.reshape(-1, field.shape[-1])
    half = len(flat) // 2
    middle = [half - 1, half] if len(flat) % 2 == 0 else [half]
    return np.partition(flat, middle, axis=0)[middle].mean(axis=0)


def apply_gain(mouth: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """``mouth * gain`` as float32 (clipped to the 8-bit range)."""
    return np.clip(mouth.astype(np.float32) * gain, 0.0, 255.0)
