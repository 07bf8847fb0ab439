"""Speed and accuracy of the default alignment (``segment(wave, transcript)``) beside another
checkout of the code, in one run (the machine is shared: only ratios of one run mean anything).

    nice env OMP_NUM_THREADS=1 .venv/bin/python -m bench.align_speed --against /tmp/before --grid 30 [--json PATH]

``--against`` is a source tree (e.g. ``git archive <commit> | tar -x -C /tmp/before``). Each
tree runs in its own process, alternating ``--repeats`` times; each process aligns the first
``--grid`` held-out GRID clips and the ``speech/`` recordings, after a warm-up alignment of the
first of each (so numba kernels of either path compile outside the timing), and
reports the CPU seconds of the ``segment`` calls as a real-time factor, and the GRID word
boundaries and ``speech/`` phone boundaries within 20 ms. Figures go to ``bench/results/align_speed.json``.

The measuring processes run this file as a script in the other tree's directory, so that they
import that tree's ``rewrite`` and ``bench`` (which need not be a package there); this module
therefore imports nothing of ``bench`` at its top.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def measure(grid_limit: int) -> dict:
    """The code of the working directory: real-time factors and accuracy on GRID and ``speech/``."""
    sys.path.insert(0, str(Path.cwd()))
    import rewrite
    from bench.align_metrics import phone_boundary_errors, summary, word_boundary_errors
    from bench.grid_split import GRID_DIR, held_out_ids
    from rewrite.audio import segment
    from tools.corpus import grid_clips, textgrid_speech
    from rewrite.media import load_audio

    speech_dir = GRID_DIR.parent / "speech"
    sets = {"grid": grid_clips(GRID_DIR, held_out_ids()[:grid_limit]),
            "speech": textgrid_speech(speech_dir / "mfa") + textgrid_speech(speech_dir / "praatio")}
    for first in (sets["grid"][0], sets["speech"][0]):   # warm-up: both models loaded, their kernels compiled
        segment(load_audio(first.audio), first.transcript)
    out: dict = {"code": str(Path(rewrite.__file__).parents[1])}
    for name, utts in sets.items():
        cpu, audio, errors = 0.0, 0.0, []
        for u in utts:
            wave = load_audio(u.audio)
            start = time.process_time()
            seg = segment(wave, u.transcript)
            cpu += time.process_time() - start
            audio += wave.size / 16000
            if name == "grid":
                errors += word_boundary_errors([(w.label, w.start, w.end) for w in u.reference.words],
                                               [(w.label, w.start, w.end) for w in seg.words])
            else:
                errors += phone_boundary_errors([(p.label, p.start, p.end) for p in u.reference.phones],
                                                [(p.label, p.start, p.end) for p in seg.phones])
        out[name] = {"x_real_time": audio / cpu, "audio_s": audio, "cpu_s": cpu,
                     "within_20ms": summary(errors)["within_20ms"]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="the other source tree")
    parser.add_argument("--grid", type=int, default=30, help="held-out GRID clips")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--json", type=Path, metavar="PATH",
                        help="where to write the figures (default: bench/results/align_speed.json)")
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(measure(args.grid)))
        return
    from bench.common import save
    trees = {"before": args.against.resolve(), "after": HERE}
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for _ in range(args.repeats):
        for name, tree in trees.items():
            env = dict(os.environ, PYTHONPATH=str(tree))
            done = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", "--grid", str(args.grid)],
                                  env=env, cwd=tree, capture_output=True, text=True, check=True)
            runs[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
    for name, results in runs.items():
        for r in results:
            print(f"{name} ({r['code']}): " + "; ".join(
                f"{s} {r[s]['x_real_time']:.1f}x real time ({r[s]['audio_s']:.0f} s audio), {r[s]['within_20ms']:.1f} % within 20 ms"
                for s in ("grid", "speech")))
    save("align_speed", {"trees": {name: str(tree) for name, tree in trees.items()}, "runs": runs}, args.json)


if __name__ == "__main__":
    main()
