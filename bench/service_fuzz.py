"""Hostile input at volume (issue 16): thousands of seeded hostile uploads (damaged real mp4/wav,
lying names and types, absurd header fields, hostile text, 0-byte and limit+1 bodies, gzip
bombs, slow and garbage bodies; ``tests/service_fuzz.py``) to a real ``rewrite serve`` with two
workers and a built subject. The first ``--run`` accepted dub jobs and ``--run-subjects``
accepted subjects run through the real pipeline; the rest are canceled (running thousands would
take hours, and the media layer's side is covered per file by the media fuzz, ``--media``).

Counts: requests, answers by class, 5xx (must be 0), 4xx without a message (0), accepted jobs
that failed with ``internal`` (0: every failure must be a clear UserError), worker processes that
died (0), files left behind (0: no staged upload, no job directory without its job).

    python -m bench.service_fuzz [--uploads 2000] [--media 2000] [--run 30] [--seed 16] [--json PATH]

Figures go to ``bench/results/service_fuzz.json``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import httpx
import sqlalchemy as sa

from service_fuzz import Tally, media_fuzz, send, uploads
from test_service_harness import (KEY_A, SUBJECT_CLIPS, running_service, transcript, video,
                                  write_wav)

from app.store import jobs
from bench.common import add_json_option, save
from rewrite.client import Client



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--uploads", type=int, default=2000)
    parser.add_argument("--media", type=int, default=2000)
    parser.add_argument("--run", type=int, default=30, help="accepted dub jobs run through the pipeline")
    parser.add_argument("--run-subjects", type=int, default=2, help="accepted subjects built")
    parser.add_argument("--seed", type=int, default=16)
    add_json_option(parser)
    args = parser.parse_args()
    os.environ["REWRITE_WARM_UP"] = "0"  # first-job speed is not measured here; start in seconds
    root = Path(tempfile.mkdtemp(prefix="fuzz-bench-"))
    samples = (write_wav(root / "line.wav", ("bbaf2n",)).read_bytes(), video("bbaf2n").read_bytes())

    start = time.perf_counter()
    cases, escaped = args.media, media_fuzz(args.seed, args.media, samples, root)
    print(f"media fuzz: {cases} damaged files, {len(escaped)} non-UserError exceptions "
          f"({time.perf_counter() - start:.0f} s)")
    for line in escaped[:20]:
        print("  ", line)

    with running_service("embedded", root / "service") as service, Client(service.url, KEY_A) as api, \
            httpx.Client(timeout=120) as raw:
        subject = api.subjects.create([video(c) for c in SUBJECT_CLIPS], [transcript(c) for c in SUBJECT_CLIPS])
        subject = api.subjects.wait(subject.id, timeout=900)
        assert subject.ready, subject.job.error
        workers_before = service.worker_pids()
        tally = Tally()
        start = time.perf_counter()
        ran = {"job": 0, "sub": 0}
        for upload in uploads(args.seed, args.uploads, wav=samples[0], mp4=samples[1], subject_id=subject.id,
                              limit_bytes=1 << 20):
            accepted = len(tally.accepted)
            send(raw, service.url, KEY_A, upload, tally)
            if len(tally.accepted) > accepted:
                ident = tally.accepted[-1]
                kind = "sub" if ident.startswith("sub") else "job"
                ran[kind] += 1
                if ran[kind] > (args.run if kind == "job" else args.run_subjects):
                    job_id = ident if kind == "job" else api.subjects.get(ident).job.id
                    api.jobs.cancel(job_id)
        sent_seconds = time.perf_counter() - start
        deadline = time.monotonic() + 1800
        store = service.store()
        while time.monotonic() < deadline:
            with store.read() as conn:
                active = conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
                    jobs.c.state.in_(["queued", "running"]))).scalar_one()
            if not active:
                break
            time.sleep(2)
        with store.read() as conn:
            rows = [dict(r._mapping) for r in conn.execute(sa.select(jobs)).all()]
        internal = [r for r in rows if r["error_code"] == "internal"]
        failed = [r for r in rows if r["state"] == "failed"]
        succeeded = [r for r in rows if r["state"] == "succeeded"]
        left = list((service.data_dir / "uploads").iterdir())
        job_dirs = {p.name for p in (service.data_dir / "jobs").iterdir()}
        orphans = job_dirs - {r["id"] for r in rows}
        crashed = len(set(workers_before) - set(service.worker_pids()))
        row = tally.row()
        print(f"uploads: {row['requests']} requests in {sent_seconds:.0f} s; 2xx {row['2xx']}, 4xx {row['4xx']}, "
              f"5xx {row['5xx']} (incl. dropped connections: {len(tally.server_errors)}); 4xx without a message "
              f"{len(tally.unclear)}; by status {dict(sorted(tally.by_status.items()))}")
        print(f"accepted and run: {min(ran['job'], args.run)} dub jobs, {min(ran['sub'], args.run_subjects)} "
              f"subjects -> {len(succeeded) - 1} succeeded, {len(failed)} failed with a clear code "
              f"({sorted({r['error_code'] for r in failed})}), {len(internal)} internal; "
              f"worker crashes {crashed}; files left behind {len(left) + len(orphans)}")
        for line in (tally.server_errors + tally.unclear)[:20]:
            print("  ", line)
        for r in internal[:10]:
            print("   internal:", r["id"], r["error_message"])
    save("service_fuzz", {
        "media": {"files": cases, "non_user_errors": len(escaped), "escaped": escaped[:20]},
        "uploads": row | {"by_status": {str(k): v for k, v in sorted(tally.by_status.items())},
                          "dropped_connections": len(tally.server_errors), "4xx_without_message": len(tally.unclear),
                          "seconds": round(sent_seconds, 1)},
        "run": {"dubs": min(ran["job"], args.run), "subjects": min(ran["sub"], args.run_subjects),
                "succeeded": len(succeeded) - 1, "failed_clear": len(failed),
                "failed_codes": sorted({r["error_code"] for r in failed}), "internal": len(internal),
                "worker_crashes": crashed, "files_left_behind": len(left) + len(orphans)},
    }, args.json)


if __name__ == "__main__":
    main()
