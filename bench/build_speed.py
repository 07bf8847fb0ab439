"""Speed of a whole ``rewrite subject build`` on long 1920x1080 footage: a baseline tree against this one.

``bench.hd`` times builds of a few seconds of footage, which model loading and segmentation
dominate; this one makes ``--seconds`` of the same kind of footage (held-out GRID s1 clips joined,
Lanczos-upscaled and grained by :func:`bench.hd.make_footage`, ``--crf`` its x264 quality: 12 as
``bench.hd`` makes it, ~65 Mbit/s of grain; a higher CRF gives the few Mbit/s of ordinary HD
footage) and times, per tree and repeat (interleaved), the process a user runs:
``rewrite subject build FOOTAGE --transcripts DIR`` with ``REWRITE_WORKERS=2`` (its default on 2
cores): wall frames/s and frames per CPU second of the process and all its workers (their
``/proc`` CPU times, polled every 0.1 s).

``--profile`` also builds once in this process with one worker (everything in this process, so
every stage is seen) and reports the CPU seconds of each stage (thread CPU time of its calls,
summed over the Python threads that made them): detection, mesh, pose fits, smoothing, mouth
crops, audio segmentation, the speaker model, the index; and the process's CPU outside the main
thread, which holds FFmpeg's decoder, x264's and swscale's threads besides the helper mesh.

    python -m bench.build_speed --baseline /path/to/main [--seconds 48] [--crf 12] [--repeats 2]
        [--footage FILE --transcripts DIR] [--profile] [--json PATH]

Figures go to ``bench/results/build_speed.json``.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import math
import os
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

from bench.common import add_json_option, run_measured, save
from bench.composite import transcripts
from bench.grid_split import held_out_ids
from bench.hd import make_footage

HERE = Path(__file__).resolve().parent.parent

PROFILED = (("rewrite.media.reader", "VideoReader._convert"), ("rewrite.face.detect", "FaceDetector.detect"),
            ("rewrite.face.mesh", "FaceMesh.run"), ("rewrite.face.reference", "fit_to_reference"),
            ("rewrite.face.reference", "mouth_image"), ("rewrite.face.lips", "mouth_appearance"),
            ("rewrite.face.track", "ShotCutDetector.is_cut"), ("rewrite.face.track", "finish"),
            ("rewrite.face.track", "follow"), ("rewrite.subject.mouths", "cut"),
            ("rewrite.subject.mouths", "write_store"), ("rewrite.media.writer", "VideoWriter.write"),
            ("rewrite.subject.build", "_segment_video"), ("rewrite.subject.build", "_track_video"),
            ("rewrite.audio.speaker", "write_for_subject"), ("rewrite.subject.build", "_write_index"),
            ("rewrite.subject.report", "write_report"))
"""(module, attribute) of the functions ``--profile`` times; the names modules import are rebound too."""


def timed_build(tree: Path, footage: Path, transcript_dir: Path, out: Path, workers: int) -> dict:
    """``rewrite subject build`` with the code of ``tree`` as its own process: wall s, CPU s (tree)."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", REWRITE_WORKERS=str(workers))
    code = ("import sys, rewrite; from rewrite.cli import main; assert rewrite.__file__.startswith(sys.argv[1]); "
            "sys.exit(main(sys.argv[2:]))")
    load = os.getloadavg()[0]
    run = run_measured([sys.executable, "-c", code, str(tree), "-q", "subject", "build", str(footage),
                        "--transcripts", str(transcript_dir), "-o", str(out)], env=env, cwd=tree, quiet=True)
    return {"wall_s": round(run.wall_s, 1), "cpu_s": round(run.cpu_s, 1), "processes": run.processes,
            "load": [round(load, 1), round(os.getloadavg()[0], 1)]}


def profile(footage: Path, transcript: str, out: Path) -> dict:
    """Build once in this process (one worker) with :data:`PROFILED` timed: per stage, calls, wall
    seconds and thread CPU seconds (summed over the threads that called it)."""
    stats: dict[str, list] = defaultdict(lambda: [0, 0.0, 0.0])
    lock = threading.Lock()
    for module_name, attribute in PROFILED:
        module = importlib.import_module(module_name)
        owner_name, _, name = attribute.rpartition(".")
        owner = getattr(module, owner_name) if owner_name else module
        original = getattr(owner, name)

        def timed(*args, _f=original, _key=attribute, **kwargs):
            wall, cpu = time.perf_counter(), time.thread_time()
            try:
                return _f(*args, **kwargs)
            finally:
                with lock:
                    s = stats[_key]
                    s[0] += 1
                    s[1] += time.perf_counter() - wall
                    s[2] += time.thread_time() - cpu

        wrapped = functools.wraps(original)(timed)
        setattr(owner, name, wrapped)
        if not owner_name:  # rebind the name where other modules imported it
            for other in list(sys.modules.values()):
                if getattr(other, "__name__", "").startswith("rewrite.") and getattr(other, name, None) is original:
                    setattr(other, name, wrapped)
    from rewrite.subject import build

    wall, cpu, main_cpu = time.perf_counter(), time.process_time(), time.thread_time()
    subject = build([footage], out, transcripts=[transcript], workers=1)
    wall, cpu, main_cpu = time.perf_counter() - wall, time.process_time() - cpu, time.thread_time() - main_cpu
    n = len(subject.frames)
    return {"frames": n, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "frames_per_cpu_s": round(n / cpu, 1),
            "cpu_ms_per_frame": round(1000 * cpu / n, 1), "main_thread_cpu_ms_per_frame": round(1000 * main_cpu / n, 1),
            "stages": {k: {"calls": v[0], "wall_s": round(v[1], 2), "cpu_s": round(v[2], 2),
                           "cpu_ms_per_frame": round(1000 * v[2] / n, 2)} for k, v in stats.items()}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", type=Path, required=True, help="another source tree (e.g. main) to compare")
    parser.add_argument("--seconds", type=float, default=48.0, help="footage length (3 s GRID clips joined)")
    parser.add_argument("--crf", type=int, default=12, help="x264 CRF of the made footage (bench.hd's: 12)")
    parser.add_argument("--grain", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--footage", type=Path, help="use this footage (made by an earlier run) instead")
    parser.add_argument("--transcripts", type=Path, help="with --footage: the directory of its transcript")
    parser.add_argument("--profile", action="store_true", help="also a per-stage CPU profile of this tree's build")
    add_json_option(parser)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="rewrite-bench-build-") as tmp:
        work = Path(tmp)
        footage, transcript_dir = args.footage, args.transcripts
        if footage is None:
            clips = held_out_ids()[: math.ceil(args.seconds / 3)]
            footage, transcript_dir = work / "footage_1920x1080.mp4", work / "transcripts"
            transcript_dir.mkdir()
            print(f"making {len(clips)} clips of 1920x1080 footage at CRF {args.crf} ...", file=sys.stderr)
            make_footage(clips, (1920, 1080), args.grain, footage, crf=args.crf)
            text = transcripts(clips)
            (transcript_dir / f"{footage.stem}.txt").write_text(" ".join(text[c] for c in clips) + "\n")
        from rewrite.media import probe

        info = probe(footage).video
        frames = int(info.frame_count)
        figures: dict = {"footage": {"size": f"{info.width}x{info.height}", "frames": frames,
                                     "seconds": round(frames / info.fps, 1), "bytes": footage.stat().st_size,
                                     "mbit_s": round(8 * footage.stat().st_size / (frames / info.fps) / 1e6, 1),
                                     "crf": args.crf if args.footage is None else None},
                         "workers": args.workers, "runs": {"baseline": [], "this": []}}
        trees = {"baseline": args.baseline.resolve(), "this": HERE}
        for repeat in range(args.repeats):
            for name, tree in trees.items():
                run = timed_build(tree, footage, transcript_dir, work / f"subject_{name}_{repeat}", args.workers)
                run |= {"fps": round(frames / run["wall_s"], 1), "frames_per_cpu_s": round(frames / run["cpu_s"], 1)}
                figures["runs"][name].append(run)
                print(f"  {name} #{repeat}: {run}", file=sys.stderr)
        for name, runs in figures["runs"].items():
            if runs:
                figures[name] = {"best_fps": max(r["fps"] for r in runs),
                                 "frames_per_cpu_s": sorted(r["frames_per_cpu_s"] for r in runs)[len(runs) // 2]}
        if args.profile:
            text = next(transcript_dir.glob(f"{footage.stem}.*")).read_text()
            figures["profile"] = profile(footage, text, work / "subject_profile")
    print_table(figures)
    save("build_speed", figures, args.json)
    return 0


def print_table(figures: dict) -> None:
    f = figures["footage"]
    print(f"\n{f['size']}, {f['frames']} frames ({f['seconds']} s, {f['mbit_s']} Mbit/s), "
          f"{figures['workers']} workers")
    print("| tree | wall frames/s (runs) | frames per CPU s (runs) | load |")
    print("| --- | ---: | ---: | --- |")
    for name in ("baseline", "this"):
        runs = figures["runs"][name]
        print(f"| {name} | {', '.join(str(r['fps']) for r in runs)} | "
              f"{', '.join(str(r['frames_per_cpu_s']) for r in runs)} | "
              f"{', '.join('{}-{}'.format(*r['load']) for r in runs)} |")
    if "profile" in figures:
        p = figures["profile"]
        print(f"\nprofile (this tree, one worker): {p['frames_per_cpu_s']} frames per CPU s, {p['cpu_ms_per_frame']} "
              f"CPU ms/frame, {p['main_thread_cpu_ms_per_frame']} of them in the main thread")
        print("| stage | calls | CPU ms/frame |")
        print("| --- | ---: | ---: |")
        for key, s in sorted(p["stages"].items(), key=lambda kv: -kv[1]["cpu_s"]):
            print(f"| {key} | {s['calls']} | {s['cpu_ms_per_frame']} |")


if __name__ == "__main__":
    sys.exit(main())
