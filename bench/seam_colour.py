"""Seam colour and flicker of the bundled demo, with the illumination matching's variants side by side.

The demo (``make demo``: 32 sample clips as the subject, the 4 held-out sentences as new audio) is
dubbed once (segment, select, plan); its frames are then composited several times in one run,
changing only how the illumination gain is smoothed over time:

- ``ours``: exponential smoothing (``render.GAIN_RATE``) that takes a field at once when its level
  jumps (:data:`rewrite.composite.color.JUMP`: the next clip comes from other light);
- ``no jump``: the same smoothing without that exception (a lagging gain after a change of clip);
- ``per frame``: no smoothing (every frame's own gain);
- ``naive``: hard mask, no illumination matching.

Per frame with a face, in CIELAB (L scaled to 0-100): ``seam`` is the distance between the mean
colour of the result and of the untouched background on the inner soft edge of the mask
(alpha 0.85-0.98, where the pasted face meets the background's): how visible the seam's colour is;
``flicker`` is the RMS frame-to-frame change of the mean colour of the mask region (alpha > 0.5),
beside the untouched background's own on the same pixels. Needs only the bundled sample.

    python -m bench.seam_colour [--cache-dir DIR] [--json PATH]   # bench/results/seam_colour.json
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import add_json_option, save
from rewrite.audio import segment
from rewrite.cli.run import sample_inputs
from rewrite.composite import color
from rewrite.pipeline import cached_subject, default_cache_dir, output_fps
from rewrite.select import DEFAULT_ALPHA, select
from rewrite.subject import Subject
from rewrite.timing import plan

render = importlib.import_module("rewrite.composite.render")  # the module (the package exports the function)

# How each variant smooths the gain: a GainSmoother factory taking render's rate.
SMOOTHERS = {
    "ours": color.GainSmoother,
    "no jump": lambda rate: color.GainSmoother(rate, jump=np.inf),
    "per frame": lambda rate: color.GainSmoother(1.0),
}


def lab(image: np.ndarray) -> np.ndarray:
    """CIELAB of a BGR uint8 image, float32, L in 0-100 and a, b centred on 0."""
    out = cv2.cvtColor(image, cv2.COLOR_BGR2LAB).astype(np.float32)
    return out * np.array([100 / 255, 1, 1], np.float32) - np.array([0, 128, 128], np.float32)


def scores(frames) -> dict[str, float]:
    """Seam colour error and flicker over the ``(original, result, composite)`` frames of a render."""
    seam, result_means, original_means = [], [], []
    for original, result, composite in frames:
        if composite.roi is None:
            continue
        x0, y0, x1, y1 = composite.roi
        alpha = composite.alpha
        inner, region = (alpha > 0.85) & (alpha < 0.98), alpha > 0.5
        ours, theirs = lab(result[y0:y1, x0:x1]), lab(original[y0:y1, x0:x1])
        seam.append(float(np.linalg.norm(ours[inner].mean(axis=0) - theirs[inner].mean(axis=0))))
        result_means.append(ours[region].mean(axis=0))
        original_means.append(theirs[region].mean(axis=0))

    def flicker(means: list[np.ndarray]) -> float:
        return float(np.sqrt(np.mean(np.sum(np.diff(np.array(means), axis=0) ** 2, axis=1))))

    seam_array = np.array(seam)
    return {"seam_mean": seam_array.mean(), "seam_p95": np.percentile(seam_array, 95), "seam_max": seam_array.max(),
            "frames_over_5": int((seam_array > 5).sum()), "flicker": flicker(result_means),
            "flicker_background": flicker(original_means), "frames": len(seam)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache-dir", type=Path, default=default_cache_dir(),
                        help="subject cache (the demo's subject is built there once, as by `make demo`)")
    add_json_option(parser)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as work:
        videos, transcripts, audio, text = sample_inputs(Path(work))
        subject = Subject.load(cached_subject(videos, transcripts, cache_dir=args.cache_dir))
        segmentation = segment(audio, text)
        fps = output_fps(subject)
        mouth_plan = plan(subject, select(subject, segmentation, alpha=DEFAULT_ALPHA), segmentation, fps)
        n_out = render.frames_needed(segmentation.duration, fps)
        sources, weights = render._fit_plan(mouth_plan, n_out)
        tracks = [subject.track(v) for v in range(len(subject.videos))]
        library = render.subject_library(subject, tracks, sources)
        background = render.choose_background(render.subject_footage(subject, tracks), n_out, fps)
        variants = [(name, {}, smoother) for name, smoother in SMOOTHERS.items()]
        variants.append(("naive", {"match_light": False, "feathered": False}, color.GainSmoother))
        print(f"bundled demo: {n_out} frames at {fps:g} fps, {len(subject.videos)} subject clips")
        print(f"{'variant':10s} {'seam dE mean':>12s} {'p95':>6s} {'max':>6s} {'>5':>4s} {'flicker':>8s} "
              f"{'(background)':>12s} {'s':>5s}")
        original = render.GainSmoother
        rows = []
        try:
            for name, options, smoother in variants:
                render.GainSmoother = smoother  # render_frames builds its smoother from this name
                start = time.perf_counter()
                row = scores(render.render_frames(background, library, sources, weights, **options))
                print(f"{name:10s} {row['seam_mean']:12.2f} {row['seam_p95']:6.2f} {row['seam_max']:6.2f} "
                      f"{row['frames_over_5']:4d} {row['flicker']:8.2f} {row['flicker_background']:12.2f} "
                      f"{time.perf_counter() - start:5.1f}")
                rows.append({"variant": name, **row})
        finally:
            render.GainSmoother = original
    save("seam_colour", {"frames": n_out, "fps": fps, "subject_clips": len(subject.videos), "variants": rows}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
