"""The summary table of docs/BENCHMARKS.md, made from the JSON results in ``bench/results/``.

A figure whose result file is present shows that file's value, with the date, the machine's load
(1-minute averages at the start and the end) and the command of its run, and the value documented
before it. A figure without one shows the value documented before results were
kept as files (its run and command are in docs/decisions/bench-*.md), marked as not re-measured in
this layout. Nothing here computes a figure: each value is read from a result as the benchmark
wrote it, or copied from the documentation.

    python -m bench.tables            # write the table into docs/BENCHMARKS.md
    python -m bench.tables --check    # exit 1 if the table there is not what the results give
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.common import RESULTS_DIR, ROOT

DOC = ROOT / "docs" / "BENCHMARKS.md"
BEGIN = "<!-- summary table: made by `python -m bench.tables` from bench/results/*.json; do not edit by hand -->"
END = "<!-- end of summary table -->"


@dataclass(frozen=True)
class Figure:
    """One row: what is measured, the goal, and where its value comes from."""

    name: str
    goal: str
    result: str
    """The result file, ``bench/results/<result>.json``."""
    measured: Callable[[Any], str | None]
    """The value as text from that result's ``figures``; ``None`` when that run did not measure it."""
    documented: str
    """The last value documented before this layout, with its date."""
    command: str
    """The command that documented value came from."""


def row(rows: list[dict], **match: Any) -> dict | None:
    """The first of ``rows`` whose fields equal ``match``."""
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def _field(rows: list[dict], key: str, fmt: str, **match: Any) -> str | None:
    """``key`` of the row matching ``match``, formatted; ``None`` when the run has no such row."""
    found = row(rows, **match)
    return None if found is None else fmt.format(found[key])


def _media(part: str, size: str) -> Callable[[Any], str | None]:
    """Ours / the ffmpeg CLI doing the same work, of one size."""
    contender = {"decode": "ffmpeg -> bgr24 pipe -> ndarray", "encode": "ffmpeg <- bgr24 pipe <- ndarray"}[part]
    return lambda f: _field(f[part], "ours_over_it", "{:.2f}", size=size, contender=contender)


def _tracking(size: str) -> Callable[[Any], str | None]:
    """Frames/s of decode + track on the wall clock and per CPU second (less sensitive to load)."""
    return lambda f: None if (r := row(f, size=size, contender="track")) is None else \
        f"{r['fps']:.0f}, {r['frames_per_cpu_s']:.0f} per CPU s"


def _smoothing(key: str, other: str, fmt: str) -> Callable[[Any], str | None]:
    """The default smoothing's figure, with another variant's of the same run beside it."""
    def pick(f: list[dict]) -> str | None:
        default, beside = row(f, smoothing="zero-phase (default)"), row(f, smoothing=other)
        return None if default is None or beside is None else f"{fmt.format(default[key])} ({fmt.format(beside[key])})"
    return pick


def _speech_span(f: dict) -> str | None:
    """Word boundaries within 20 ms on padded clips under each bed: the HMM span (the level threshold's)."""
    rows = f["segment"]
    return ", ".join(f"{bed} {rows[f'GRID pad {bed}']['hmm']['within_20ms']:.1f} % "
                     f"({rows[f'GRID pad {bed}']['threshold']['within_20ms']:.1f} %)" for bed in ("white 10 dB", "music 10 dB"))


def _insert_scale(f: dict) -> str:
    """Per edit: the insert's CPU-time ratio to the ffmpeg re-encode (wall-time ratio), its peak RSS."""
    return ", ".join(f"{r['ratio_cpu']:.2f} ({r['ratio_wall']:.2f}), {r['peak_rss_mb']:.0f} MB "
                     f"({r['minutes']:g} min {r['size']}, {r['lines']} lines)" for r in f["scale"])


def _seam(f: dict) -> str | None:
    """Frames with a seam over 5 ΔE, ours and the naive paste's."""
    ours, naive = row(f["variants"], variant="ours"), row(f["variants"], variant="naive")
    return None if ours is None or naive is None else \
        f"{ours['frames_over_5']} of {f['frames']} ({naive['frames_over_5']})"


def _ours_and_sphinx(*keys: str, fmt: str) -> Callable[[Any], str | None]:
    """The default aligner's figure at ``keys``, with PocketSphinx's of the same run beside it."""
    def pick(f: dict) -> str:
        ours, sphinx = f["systems"]["ours"], f["systems"]["pocketsphinx"]
        for key in keys:
            ours, sphinx = ours[key], sphinx[key]
        return f"{fmt.format(ours)} (PocketSphinx {fmt.format(sphinx)})"
    return pick


def _speaker(name: str) -> Callable[[Any], str | None]:
    """Boundaries within 20 ms and MAE of one row, without and with the speaker model."""
    def pick(f: dict) -> str | None:
        r = row(f["rows"], row=name)
        return None if r is None else (f"{r['auto']['within_20ms']:.1f} % -> {r['auto+speaker']['within_20ms']:.1f} % "
                                       f"(MAE {r['auto']['mae_ms']:.0f} -> {r['auto+speaker']['mae_ms']:.0f} ms)")
    return pick


def _align_speed(corpus: str) -> Callable[[Any], str]:
    """Real-time factors of this tree's runs, the other tree's beside them."""
    def pick(f: dict) -> str:
        runs = [r[corpus]["x_real_time"] for r in f["runs"]["after"]]
        before = [r[corpus]["x_real_time"] for r in f["runs"]["before"]]
        return f"{', '.join(f'{x:.0f}x' for x in runs)} (the tree before: {', '.join(f'{x:.0f}x' for x in before)})"
    return pick


def _hd(key: str, size: str, fmt: str) -> Callable[[Any], str | None]:
    """This tree's figure at one frame size."""
    return lambda f: None if (r := row(f, size=size)) is None else fmt.format(r["this"][key])


def _render_speed(size: str) -> Callable[[Any], str | None]:
    """Render frames/s (best wall time of the repeats) and frames per CPU second (median), one size,
    with the ffmpeg CLI's re-encode of the same frames in the same run (what the load left of the machine)."""
    def pick(f: dict) -> str | None:
        r = row(f["speed"], size=size)
        return None if r is None else (f"{r['render_fps']:.0f}; {1000 / r['render_cpu_ms']:.0f} per CPU s (ffmpeg CLI "
                                       f"re-encoding the same: {r['ffmpeg_fps']:.0f}; {1000 / r['ffmpeg_cpu_ms']:.0f} "
                                       "per CPU s)")
    return pick


def _build_45min(f: dict) -> str:
    """The timed build extrapolated to 45 minutes: wall time under the run's load, and its CPU time
    over 2 cores (what 2 idle cores would take)."""
    text = f"{f['extrapolated_45min_wall_s'] / 60:.1f} min wall ({f['footage_s'] / 60:.1f} min built)"
    if "extrapolated_45min_on_2_cores_s" in f:
        text += f", {f['extrapolated_45min_on_2_cores_s'] / 60:.1f} min of its CPU time on 2 cores"
    return text


def _build_speed(f: dict) -> str:
    """Whole-process build of long 1080p footage: this tree's best wall frames/s and median frames per
    CPU second, the tree before beside them, and what the footage was."""
    footage, this, before = f["footage"], f["this"], f["baseline"]
    return (f"{this['best_fps']:.1f}; {this['frames_per_cpu_s']:.1f} per CPU s (the tree before: "
            f"{before['best_fps']:.1f}; {before['frames_per_cpu_s']:.1f}) on {footage['frames']} frames at "
            f"{footage['mbit_s']:.0f} Mbit/s")


def _hd_sharpness(size: str) -> Callable[[Any], str | None]:
    """This tree's dub sharpness at one frame size, the footage's own detail kept, the passthrough ceiling."""
    def pick(f: list[dict]) -> str | None:
        if (r := row(f, size=size)) is None:
            return None
        ceiling = r["passthrough"]["output"]
        return (f"{r['this']['sharpness_median']:.3f}; detail kept {r['this']['detail_kept_median']:.3f} "
                f"(passthrough at the dub's settings: {ceiling['sharpness_median']:.3f}; "
                f"{ceiling['detail_kept_median']:.3f}; the tree before: {r['baseline']['sharpness_median']:.3f}; "
                f"{r['baseline']['detail_kept_median']:.3f})")
    return pick


def _status_p95(f: list[dict]) -> str:
    """Status p95 under load per backend, of the code tree run last (``bench.service --roots``:
    the new one), with idle and the earlier tree's beside it."""
    measured = [r for r in f if r.get("root") == f[-1].get("root")]
    before = {r["backend"]: r for r in f if r.get("root") != f[-1].get("root")}
    return ", ".join(f"{r['backend']} {r['loaded'][1]:.0f} ms (idle {r['idle'][1]:.0f}"
                     + (f"; {before[r['backend']]['commit']}: {before[r['backend']]['loaded'][1]:.0f}"
                        if r["backend"] in before else "") + ")" for r in measured)


def _jobs_complete(f: list[dict]) -> str:
    """``bench.service``: per backend, whether every job completed once with one output."""
    return ", ".join(f"{r['backend']} {r['jobs']} jobs: {'yes' if all(r['checks'].values()) else 'NO'}" for r in f)


def _status_side_by_side(f: list[dict]) -> str:
    """``bench.service_status``: client p95 of the code tree run last in each round against the
    first, and its app time (``Server-Timing``) p95, as ranges over the rounds."""
    def span(values: list[float]) -> str:
        return f"{min(values):.0f}-{max(values):.0f}" if len(values) > 1 else f"{values[0]:.0f}"

    first, last = f[0]["root"], f[-1]["root"]
    before = [r["status_ms"][1] for r in f if r["root"] == first]
    after = [r for r in f if r["root"] == last]
    app = [r["app_ms"][1] for r in after if r.get("app_ms")]
    return (f"client {span(before)} -> {span([r['status_ms'][1] for r in after])} ms"
            + (f" (app {span(app)} ms)" if app else "") + f", {len(after)} rounds")


def _per_row(key: str, label: str, fmt: str) -> Callable[[Any], str]:
    """``key`` of every row, each labelled."""
    return lambda f: ", ".join(f"{r[label]}: {fmt.format(r[key])}" for r in f)


FIGURES = [
    Figure("Decode 360x288: `VideoReader` / ffmpeg CLI to a bgr24 pipe (frames/s)", ">= 0.8", "media",
           _media("decode", "360x288"), "1.24 (2026-12-12)", "python -m bench.media --repeats 3"),
    Figure("Decode 1280x720: `VideoReader` / ffmpeg CLI to a bgr24 pipe", ">= 0.8", "media",
           _media("decode", "1280x720"), "1.08 (2026-12-12)", "python -m bench.media --repeats 3"),
    Figure("Encode 360x288: `VideoWriter` / ffmpeg CLI from a bgr24 pipe", ">= 0.8", "media",
           _media("encode", "360x288"), "1.00 (2026-12-12)", "python -m bench.media --repeats 3"),
    Figure("Encode 1280x720: `VideoWriter` / ffmpeg CLI from a bgr24 pipe", ">= 0.8", "media",
           _media("encode", "1280x720"), "0.96 (2026-12-12)", "python -m bench.media --repeats 3"),
    Figure("Face tracking 360x288, decode + track (frames/s; per CPU second)", ">= 150", "face-throughput",
           _tracking("360x288"), "188, 187 per CPU s (2026-12-12, load ~7)", "python -m bench.face throughput --clips 8 --repeats 3"),
    Figure("Face tracking 1280x720, decode + track (frames/s; per CPU second)", ">= 60", "face-throughput",
           _tracking("1280x720"), "176, 116 per CPU s (2026-12-12, load ~7)", "python -m bench.face throughput --clips 8 --repeats 3"),
    Figure("Landmark smoothing (default): head jitter on a still head (% IOD; unsmoothed)", "none set",
           "face-smoothing", _smoothing("head jitter %IOD", "none", "{:.3f}"),
           "0.081 (unsmoothed 0.308; 2026-12-12)", "python -m bench.face smoothing --clips 40"),
    Figure("Landmark smoothing (default): lip lag behind the unsmoothed track (ms; causal filter)", "none set",
           "face-smoothing", _smoothing("lip lag ms", "causal one-euro", "{:.2f}"),
           "0.24 (causal filter 3.98; 2026-12-12)", "python -m bench.face smoothing --clips 40"),
    Figure("GRID word boundaries within 20 ms, default aligner (90 held-out clips)", ">= 84 %", "align",
           _ours_and_sphinx("grid_word_boundaries", "within_20ms", fmt="{:.1f} %"),
           "84.3 % (PocketSphinx 67.0 %; 2026-12-17: the default chose the GRID model on all 90 clips, its ours-grid column)",
           "python -m bench.align"),
    Figure("`speech/` phone boundaries within 20 ms, default (6 recordings of other speakers)",
           ">= 80 %, above PocketSphinx", "align", _ours_and_sphinx("speech_phone_boundaries", "within_20ms", fmt="{:.1f} %"),
           "79.8 % (PocketSphinx 51.8 %; 2026-12-17): not met", "python -m bench.align"),
    Figure("`speech/` free phone recognition, phone error rate", "below PocketSphinx", "align",
           _ours_and_sphinx("speech_phone_error_rate_pct", fmt="{:.1f} %"),
           "68.7 % (PocketSphinx 70.7 %; 2026-12-17)", "python -m bench.align"),
    Figure("Largest word boundary error anywhere (s; words said, noise markers not counted)", "<= 0.5", "align",
           _ours_and_sphinx("max_word_error_s", fmt="{:.2f}"), "1.37 (PocketSphinx 1.86; 2026-12-17): not met",
           "python -m bench.align"),
    Figure("Alignment speed, the GRID speaker's voice (x real time, one core)", ">= 100x", "align_speed",
           _align_speed("grid"), "110x, 84x, 91x (2026-12-17, 6f1ceef, load 3.8 -> 1.4)",
           "python -m bench.align_speed --against /tmp/before --grid 30 --repeats 3"),
    Figure("Alignment speed, other voices (`speech/`, x real time, one core)", ">= 100x", "align_speed",
           _align_speed("speech"), "18x, 21x, 19x (2026-12-17, 6f1ceef, load 3.8 -> 1.4): not met",
           "python -m bench.align_speed --against /tmp/before --grid 30 --repeats 3"),
    Figure("Peak memory aligning ~10 minutes of speech", "none set", "robust-rss",
           lambda f: f"{f[-1]['peak_rss_mb']:.0f} MB for {f[-1]['minutes']:.1f} min "
                     f"({f[-1]['rss_before_mb']:.0f} MB after loading)",
           "541 MB for 9.9 min (387 MB after loading; 2026-12-17)", "python -m bench.robust --rss"),
    Figure("Speaker model: `speech/mfa` phones within 20 ms, leave-one-out (without -> with)", "none set", "speaker",
           _speaker("speech/mfa, leave-one-out (phones)"), "79.7 % -> 80.2 % (MAE 37 -> 30 ms; 2026-12-17)",
           "python -m bench.speaker --grid-footage 20 --grid-test 20"),
    Figure("Long noisy ends (5 s before, 8 s after): GRID word boundaries within 20 ms, HMM speech span "
           "(the level threshold)", "none set", "vad", _speech_span,
           "white 10 dB 80.0 % (18.3 %), music 10 dB 48.3 % (0.0 %) on 5 clips (2026-12-17)",
           "python -m bench.vad --clips 30 --segment-clips 5"),
    Figure("Lip sync: inner-lip r of the full method, held-out GRID clips", ">= 0.89", "reconstruct",
           lambda f: "{:.3f} [{:.3f}, {:.3f}]".format(*f["test_internal"]["full"]["r"]),
           "0.893 [0.880, 0.906] (90 clips, 2026-12-12)", "python -m bench.reconstruct --workers 2"),
    Figure("Selection + time alignment of ~60 s of audio", "< 1 s", "reconstruct",
           lambda f: None if "60.0" not in f["speed"] else f"{1000 * f['speed']['60.0']['seconds']:.0f} ms",
           "149 ms for 63 s (2026-12-12)", "python -m bench.reconstruct --workers 2"),
    Figure("Subject build of 45 min of GRID footage (extrapolated from a timed build)", "< 15 min", "reconstruct-build",
           _build_45min, "4.7 min (2026-12-12)", "python -m bench.reconstruct --time-build 3 --workers 1"),
    Figure("Subject build of 47 s of grained 1920x1080 footage (bench.hd's kind, x264 CRF 12), whole process "
           "(`rewrite subject build`, 2 workers): frames/s; per CPU second", ">= 25", "build_speed", _build_speed,
           "0.8; 5.1 per CPU s on 148 frames (bench.hd, 2026-12-17)",
           "python -m bench.hd --baseline /tmp/base --clips 2"),
    Figure("Subject build of the same 1920x1080 footage re-encoded at x264 CRF 20 (17 Mbit/s), whole process "
           "(`rewrite subject build`, 2 workers): frames/s; per CPU second", ">= 25", "build_speed-crf20",
           _build_speed, "not measured before 2026-12-17", "python -m bench.build_speed --baseline /tmp/base"),
    Figure("Mouth sharpness, identity dub of grained 1280x720 footage over the footage (lips box; detail kept)",
           ">= 0.9", "hd-1280x720", _hd_sharpness("1280x720"), "1.131; detail kept 0.743 (2026-12-17, before round 2)",
           "python -m bench.hd --baseline /tmp/base --clips 4"),
    Figure("Mouth sharpness, identity dub of grained 1920x1080 footage over the footage (lips box; detail kept)",
           ">= 0.9", "hd-1920x1080", _hd_sharpness("1920x1080"), "1.035; detail kept 0.718 (2026-12-17, before round 2)",
           "python -m bench.hd --baseline /tmp/base --sizes 1920x1080 --clips 2"),
    Figure("Mouth sharpness on grained 1280x720 footage, over passthrough at the dub's settings", ">= 0.9", "hd-1280x720",
           _hd("sharpness_vs_passthrough_output", "1280x720", "{:.3f}"), "0.915 (2026-12-17)",
           "python -m bench.hd --baseline /tmp/base --clips 4"),
    Figure("Mouth sharpness, identity dub of grained 1280x720 footage over the footage (lips box)", ">= 0.9",
           "hd-factors", lambda f: f"{f['dub (output encoder)']:.3f}; detail kept {f['dub: detail kept']:.3f} "
                                   f"(store alone {f['store']:.3f}; {f['store: detail kept']:.3f}, warp alone "
                                   f"{f['warp (own frame, exact crops)']:.3f}; output CRF {f['output_crf']} "
                                   f"{f['output_x264_params']})",
           "1.127; detail kept 0.742 (2026-12-17, before round 2)", "python -m bench.hd --factors SUBJECT FOOTAGE TRANSCRIPT"),
    *(Figure(f"Identity test on grained {size} footage (bench.hd's): lips PSNR of the dub, mean / worst frame",
             ">= 36 dB / >= 24 dB", name, lambda f: "{:.2f} / {:.2f} dB".format(*f["dub: lips PSNR mean / min (dB)"]),
             before, "python -m bench.hd --factors SUBJECT FOOTAGE TRANSCRIPT")
      for size, name, before in (("360x288", "hd-factors-360x288", "not measured at this size before 2026-12-17"),
                                 ("1280x720", "hd-factors", "not tabled before 2026-12-17"),
                                 ("1920x1080", "hd-factors-1920x1080", "not measured at this size before 2026-12-17"))),
    Figure("Subject size / footage size, 360x288", "<= 2", "hd-360x288", _hd("size_ratio", "360x288", "{:.2f}"),
           "1.70 (2026-12-17)", "python -m bench.hd --baseline /tmp/base --clips 4"),
    Figure("Subject size / footage size, 1920x1080", "<= 2", "hd-1920x1080", _hd("size_ratio", "1920x1080", "{:.2f}"),
           "1.15 (2026-12-17)", "python -m bench.hd --baseline /tmp/base --sizes 1920x1080 --clips 2"),
    Figure("Render 360x288, decode + composite + encode (frames/s; per CPU second)", ">= 150", "composite-speed",
           _render_speed("360x288"),
           "74 (ffmpeg CLI 251) on the slower machine of 2026-12-17's round 4; 202 with subject format 2 (2026-12-12)",
           "python -m bench.composite --parts speed --repeats 3"),
    Figure("Render 1280x720, decode + composite + encode (frames/s; per CPU second)", ">= 34", "composite-speed",
           _render_speed("1280x720"),
           "27 (ffmpeg CLI 39) on the slower machine of 2026-12-17's round 4; 34.0 with subject format 2 (2026-12-12)",
           "python -m bench.composite --parts speed --repeats 3"),
    Figure("Render 1920x1080, decode + composite + encode (frames/s; per CPU second)", ">= 20", "composite-speed",
           _render_speed("1920x1080"), "14 (ffmpeg CLI 17) on the slower machine of 2026-12-17's round 4",
           "python -m bench.composite --parts speed --repeats 3"),
    Figure("Compositing selected mouths: PSNR of the jaw region, ours (naive paste)", "above the naive paste",
           "composite", lambda f: None if not f["quality"] else
           f"{f['quality']['selected/ours']['psnr']:.2f} dB ({f['quality']['selected/naive']['psnr']:.2f} dB)",
           "28.39 dB (25.72 dB; 2026-12-12)", "python -m bench.composite --parts quality"),
    Figure("Identity test on the in-the-wild corpus: PSNR mouth, mean over clips", ">= 36 dB", "composite-identity",
           lambda f: f"{f['mean_psnr']:.1f} dB",
           "42.8 dB (2026-12-17, commit 0f0d94a); 44.6 dB before the mouth store",
           "python -m bench.composite --parts identity --corpus /tmp/rewrite-wild-corpus"),
    Figure("Identity test: worst frame", ">= 24 dB", "composite-identity", lambda f: f"{f['worst_psnr']:.2f} dB",
           "27.27 dB (2026-12-17, commit 0f0d94a); 20.75 dB earlier that day: not met",
           "python -m bench.composite --parts identity --corpus /tmp/rewrite-wild-corpus"),
    Figure("Identity test: frames below 24 dB, per clip", "0", "composite-identity",
           lambda f: _per_row("frames_below_24", "clip", "{}")(f["identity"]),
           "0 on each (2026-12-17, commit 0f0d94a); 11 (closeup512_motion), 1 (closeup512_turn22) earlier that day",
           "python -m bench.composite --parts identity --corpus /tmp/rewrite-wild-corpus"),
    Figure("Turning heads: frames shown beyond the plausibility limit (passed through)", "0", "composite-identity",
           lambda f: ", ".join(f"{r['clip']}: {r['shown_beyond_limit']} ({r['passed_through']})" for r in f["turned"]),
           "0 on 3 clips (25, 22, 21 passed through; 2026-12-17)",
           "python -m bench.composite --parts identity --corpus /tmp/rewrite-wild-corpus"),
    Figure("Seam colour across recording sessions: frames with a seam over 5 ΔE (naive paste)", "none set",
           "seam_colour", _seam,
           "0 of 298 (naive paste 251; 2026-12-12)", "python -m bench.seam_colour"),
    Figure("Insert mode: min PSNR of the frames outside the windows", ">= 40 dB", "insert-fidelity",
           lambda f: ", ".join(f"{r['psnr_outside_min']:.2f} dB" for r in f["fidelity"] if "psnr_outside_min" in r),
           "44.20 dB (2026-12-17)", "python -m bench.insert --parts fidelity"),
    Figure("Insert mode: time / ffmpeg re-encoding the same edit, CPU (wall); peak RSS", "<= 1.5; flat",
           "insert-scale", _insert_scale,
           "1.68 (3 min 1280x720), 1.55 (10 min 360x288), wall clock (2026-12-17): not met",
           "python -m bench.insert --parts scale --minutes 3 --size 1280x720"),
    Figure("Insert mode, the issue's edit (10 min 1280x720, 5 lines): time / ffmpeg re-encode, CPU (wall); peak RSS",
           "<= 1.5; flat", "insert-scale-10m", _insert_scale, "not run before 2026-12-17",
           "python -m bench.insert --parts scale --minutes 10 --size 1280x720 --lines 5 --first ffmpeg"),
    Figure("Insert mode at 360x288: time / ffmpeg re-encoding the same edit, CPU (wall); peak RSS", "<= 1.5; flat",
           "insert-scale-360x288", _insert_scale,
           "1.55 (10 min), wall clock; 474 MB (1 min), 478 MB (10 min) (2026-12-17)",
           "python -m bench.insert --parts scale --minutes 1,10 --size 360x288"),
    Figure("Service: jobs complete, none lost or duplicated (both backends)", "all", "service", _jobs_complete,
           "yes for 200 jobs on each backend (2026-12-12)",
           "python -m bench.service --jobs 200 --threads 20 --backends embedded,redis+postgres"),
    Figure("Service: status p95 with every worker busy (1-minute subject)", "< 50 ms", "service-1min",
           _status_p95,
           "110 ms embedded, 74 ms Redis + PostgreSQL (idle 115, 84; 2026-12-17): not met",
           "python -m bench.service --jobs 20 --threads 10 --backends embedded,redis+postgres --subject-clips 20 "
           "--json bench/results/service-1min.json"),
    Figure("Service: status p95 with every worker busy, this code beside the code before (3-clip subject)",
           "< 50 ms", "service-load", _status_p95, "none before 2026-12-17",
           "python -m bench.service --jobs 20 --threads 10 --backends embedded --roots BASELINE_TREE,. "
           "--json bench/results/service-load.json"),
    Figure("Service: status p95, 10 caller processes, 2 busy-loop workers, code before -> this code", "< 50 ms",
           "service_status", _status_side_by_side, "none before 2026-12-17",
           "python -m bench.service_status --roots BASELINE_TREE,. --rounds 3"),
    Figure("Hostile uploads: 5xx answers, jobs failed `internal`", "0, 0", "service_fuzz",
           lambda f: f"{f['uploads']['5xx']}, {f['run']['internal']} ({f['uploads']['requests']} requests)",
           "0, 0 (2000 requests, 2026-12-17)", "python -m bench.service_fuzz --uploads 2000 --run 20"),
    Figure("Damaged media: exceptions other than `UserError`", "0", "service_fuzz",
           lambda f: f"{f['media']['non_user_errors']} of {f['media']['files']} files",
           "0 of 2000 files (2026-12-17)", "python -m bench.service_fuzz --media 2000"),
    Figure("Outages (Redis, PostgreSQL, a worker): jobs lost, duplicated", "0, 0", "service_outages",
           lambda f: f"{sum(r['lost'] for r in f)}, {sum(r['duplicated'] for r in f)} ({len(f)} faults)",
           "0, 0 (six faults, 2026-12-17)", "python -m bench.service_outages --jobs 10"),
    Figure("Worker warm-up: first dub job's latency, warm-up on / off", "none set", "service_warmup",
           lambda f: _field(f["medians"], "on_over_off", "{:.2f}", measure="dub 1 latency"),
           "0.30 (2026-12-12)", "python -m bench.service_warmup --rounds 3"),
]


def load(result: str, results_dir: Path) -> dict | None:
    """The result file ``<result>.json``, or ``None`` when that benchmark has not written one."""
    path = results_dir / f"{result}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _cell(text: str) -> str:
    """``text`` safe inside a markdown table cell."""
    return text.replace("|", "\\|")


def table(results_dir: Path = RESULTS_DIR) -> str:
    """The summary table, as markdown."""
    lines = ["| figure | goal | measured | command |", "| --- | --- | --- | --- |"]
    for figure in FIGURES:
        result = load(figure.result, results_dir)
        value = None if result is None else figure.measured(result["figures"])
        if value is None:
            measured = f"{figure.documented}; *documented, not re-measured in this layout*"
            command = figure.command
        else:
            machine = result["machine"]
            measured = (f"**{value}** ({result['finished'][:10]}, commit {result['commit'][:7]}, load "
                        f"{machine['load_at_start'][0]:.1f} -> {machine['load_at_end'][0]:.1f} on {machine['nproc']} "
                        f"cores); before: {figure.documented}")
            command = result["command"]
        lines.append(f"| {_cell(figure.name)} | {_cell(figure.goal)} | {_cell(measured)} | `{_cell(command)}` |")
    return "\n".join(lines)


def replaced(document: str, new_table: str) -> str:
    """``document`` with the text between the markers replaced by ``new_table``."""
    if BEGIN not in document or END not in document:
        sys.exit(f"{DOC}: the markers of the summary table are missing ({BEGIN!r} ... {END!r})")
    head, rest = document.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{new_table}\n{END}{tail}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check that docs/BENCHMARKS.md is up to date")
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, help="the directory of JSON results")
    parser.add_argument("--print", action="store_true", help="print the table instead of writing it")
    args = parser.parse_args()
    new_table = table(args.results)
    if args.print:
        print(new_table)
        return 0
    document = DOC.read_text()
    updated = replaced(document, new_table)
    if args.check:
        if updated != document:
            print(f"{DOC} is not what bench/results gives: run python -m bench.tables", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(updated)
    return 0


if __name__ == "__main__":
    sys.exit(main())
