"""Never a broken face: a per-frame measure of whether a mouth image can be pasted into a frame.

The paste is a 2-D warp of a pose-normalised mouth image. It is right when the background face is
seen about as the mouth image's source face was; it is a monster when the background head is
turned far (a frontal mouth stretched onto the cheek), when the two poses differ a lot, when the
warp has to squeeze the mouth anisotropically, or when the mesh itself was unsure where the face is.
Every term is a ratio to its limit, so ``1`` is the edge of what looks right, and a frame's
*implausibility* is the largest of them; a frame above 1 is passed through unchanged
(:func:`rewrite.composite.render.render_frames`) and counted in the dub's report.

All measures come from the face tracks (landmarks, transforms, mesh scores): nothing is decoded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_YAW = 25.0
"""Background head turn (degrees) beyond which a mostly frontal mouth no longer fits the face."""
MAX_YAW_GAP = 12.0
"""Yaw difference (degrees) between the mouth image's source frame and the background frame."""
MAX_PITCH_GAP = 0.12
"""Nod difference between source and background: change of the nose's height between the eyes
and the mouth, as a fraction of that distance (about 12 degrees of pitch)."""
MIN_SCORE = 0.75
"""Mesh face-presence score below which the background frame's landmarks are not trusted."""
MAX_DISTORTION = 0.12
"""Anisotropy of the source -> background map, ``log(s_max / s_min)`` of its linear part (a
12 % squeeze of the mouth along one axis relative to the other)."""
MAX_JAW_SHIFT = 0.12
"""Largest move of a jaw-line point in the jaw warp, in jaw widths."""

TERMS = ("yaw", "yaw_gap", "pitch_gap", "score", "distortion", "jaw_shift")


def yaw(landmarks: np.ndarray) -> np.ndarray:
    """Head turn in degrees of ``float[..., 468, 2]`` landmarks (the vectorised
    :func:`rewrite.face.track.yaw_degrees`: where the nose tip sits between the outer eye corners)."""
    a, b, nose = (landmarks[..., i, :].astype(np.float64) for i in (33, 263, 1))
    axis = b - a
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-9)
    d_left = np.sum((nose - a) * axis, axis=-1)
    d_right = np.sum((b - nose) * axis, axis=-1)
    return np.degrees(np.arctan(1.0325 * (d_left - d_right) / np.maximum(d_left + d_right, 1e-9)))


def pitch_index(landmarks: np.ndarray) -> np.ndarray:
    """Where the nose tip sits between the eye line and the upper lip, along the face's vertical.

    Nodding moves the nose tip (which stands in front of the face) up or down against the eyes and
    the upper lip; the fraction changes by about 0.1 per 10 degrees. It is compared between frames
    (a gap), never against an absolute frontal value, which differs between faces.
    """
    right_eye, left_eye = landmarks[..., 33, :].astype(np.float64), landmarks[..., 263, :].astype(np.float64)
    eyes = (right_eye + left_eye) / 2
    across = left_eye - right_eye
    down = np.stack([-across[..., 1], across[..., 0]], axis=-1)
    down /= np.maximum(np.linalg.norm(down, axis=-1, keepdims=True), 1e-9)
    nose = np.sum((landmarks[..., 1, :] - eyes) * down, axis=-1)
    lip = np.sum((landmarks[..., 0, :] - eyes) * down, axis=-1)
    return nose / np.where(np.abs(lip) > 1e-6, lip, 1e-6)


def distortion(source_to_reference: np.ndarray, background_to_reference: np.ndarray) -> np.ndarray:
    """``log(s_max / s_min)`` of the linear part of ``inv(M_bg) @ M_src`` (0: a similarity).

    That map carries the source frame's face onto the background's through the reference: when the
    two faces are seen alike it only moves, turns and scales; when one is turned or nodded against
    the other it squeezes the mouth along one axis, which reads as a deformed mouth.
    """
    source = np.asarray(source_to_reference, np.float64)
    background = np.asarray(background_to_reference, np.float64)
    linear = np.linalg.inv(background[..., :2, :2]) @ source[..., :2, :2]
    s = np.linalg.svd(linear, compute_uv=False)
    return np.log(s[..., 0] / np.maximum(s[..., 1], 1e-9))


@dataclass(frozen=True)
class Plausibility:
    """Per output frame, the terms (``TERMS``, each a ratio to its limit) and their maximum.

    ``values`` are the raw measures in their own units (degrees, fractions), for the report.
    """

    ratios: dict[str, np.ndarray]
    values: dict[str, np.ndarray]

    @property
    def worst(self) -> np.ndarray:
        """``float[N]``: the largest ratio of every frame (above 1: passed through)."""
        return np.max(np.stack([self.ratios[t] for t in TERMS]), axis=0)

    @property
    def ok(self) -> np.ndarray:
        return self.worst <= 1.0

    def report(self, usable: np.ndarray) -> dict:
        """The ``plausibility`` section of a dub's report: counts, the worst frames, the limits."""
        worst = self.worst
        failed = usable & (worst > 1.0)
        shown = usable & ~failed
        reasons = {t: int(np.count_nonzero(failed & (self.ratios[t] > 1.0))) for t in TERMS}
        frames = [{"frame": int(n), "worst": round(float(worst[n]), 3),
                   **{t: round(float(self.values[t][n]), 3) for t in TERMS}}
                  for n in np.flatnonzero(usable)]
        return {
            "limits": {"yaw": MAX_YAW, "yaw_gap": MAX_YAW_GAP, "pitch_gap": MAX_PITCH_GAP,
                       "score": MIN_SCORE, "distortion": MAX_DISTORTION, "jaw_shift": MAX_JAW_SHIFT},
            "passed_through": int(np.count_nonzero(failed)),
            "passed_through_by_reason": reasons,
            "max_worst_shown": round(float(worst[shown].max()), 3) if shown.any() else None,
            "frames": frames,
        }


def measure(background_yaw: np.ndarray, background_pitch: np.ndarray, background_score: np.ndarray,
            background_to_reference: np.ndarray, source_yaw: np.ndarray, source_pitch: np.ndarray,
            source_to_reference: np.ndarray, jaw_shift: np.ndarray) -> Plausibility:
    """The :class:`Plausibility` of N output frames from per-frame arrays of the background frame
    and of the mouth image's main source frame (``jaw_shift`` in jaw widths)."""
    values = {
        "yaw": np.abs(background_yaw),
        "yaw_gap": np.abs(background_yaw - source_yaw),
        "pitch_gap": np.abs(background_pitch - source_pitch),
        "score": np.asarray(background_score, np.float64),
        "distortion": distortion(source_to_reference, background_to_reference),
        "jaw_shift": np.asarray(jaw_shift, np.float64),
    }
    ratios = {
        "yaw": values["yaw"] / MAX_YAW,
        "yaw_gap": values["yaw_gap"] / MAX_YAW_GAP,
        "pitch_gap": values["pitch_gap"] / MAX_PITCH_GAP,
        # 1 at MIN_SCORE, 0 at a certain face
        "score": (1.0 - values["score"]) / (1.0 - MIN_SCORE),
        "distortion": values["distortion"] / MAX_DISTORTION,
        "jaw_shift": values["jaw_shift"] / MAX_JAW_SHIFT,
    }
    return Plausibility(ratios, values)


def servable(landmarks: np.ndarray, score: np.ndarray, present: np.ndarray) -> np.ndarray:
    """``bool[N]``: background frames any near-frontal mouth can serve (head not turned beyond
    :data:`MAX_YAW`, not nodded far from the footage's median, mesh sure of the face): what a
    background stretch is chosen from."""
    ok = present & (np.asarray(score) >= MIN_SCORE)
    if not ok.any():
        return ok
    turn = yaw(landmarks[ok])
    nod = pitch_index(landmarks[ok])
    good = (np.abs(turn) <= MAX_YAW) & (np.abs(nod - np.median(nod)) <= MAX_PITCH_GAP)
    out = np.zeros(len(present), bool)
    out[np.flatnonzero(ok)[good]] = True
    return out
