"""First-job latency of a fresh service worker, with and without its warm-up
(``REWRITE_WARM_UP``, :func:`rewrite.pipeline.warm_up`), side by side in one run.

Each round starts real ``rewrite serve --workers 1`` processes (embedded backend) on a new data
dir, once with the warm-up off and once on, in alternating order: a subject job is the worker's
first job; the service is then restarted on the same data dir and two dub jobs follow, the first
job and the second job of the new worker. Reported per job: its run time in the worker
(``timings.running_seconds``) and the client's latency from submission to the end; and the
start-up time of the service (until ``/readyz`` counts the worker), where the warm-up now goes.

    python -m bench.service_warmup [--rounds 3] [--json PATH]   # bench/results/service_warmup.json

Uses the bundled sample (a 3-clip subject, held-out clips as the new audio), not ``../shared``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from test_service_harness import (HELD_OUT, KEY_A, SUBJECT_CLIPS, Backend, Service, transcript,
                                  video)

from bench.common import add_json_option, save
from rewrite.client import Client

DUB_CLIP = HELD_OUT[1]  # not rewrite.pipeline.WARM_UP_CLIP: the warm-up must not have seen the job's audio
MEASURES = ("start", "subject run", "subject latency", "dub 1 run", "dub 1 latency", "dub 2 run", "dub 2 latency")


def started(data_dir: Path) -> tuple[Service, float]:
    """A running one-worker service on ``data_dir`` and the seconds it took to be ready."""
    start = time.perf_counter()
    service = Service(Backend("embedded", {}, None, split=False), data_dir, workers=1).start()
    return service, time.perf_counter() - start


def timed_job(client: Client, submit) -> tuple[float, float]:
    """(run seconds in the worker, client latency submission to end) of the job ``submit()`` makes."""
    start = time.perf_counter()
    job = client.jobs.wait(submit().id)
    latency = time.perf_counter() - start
    assert job.state == "succeeded", job.error
    return job.raw["timings"]["running_seconds"], latency


def one_round(warm_up: bool, root: Path) -> dict[str, float]:
    """The measures of one round (see the module docstring)."""
    os.environ["REWRITE_WARM_UP"] = "1" if warm_up else "0"
    data_dir = root / ("warm" if warm_up else "cold") / "data"
    figures: dict[str, float] = {}
    service, figures["start"] = started(data_dir)
    try:
        with Client(service.url, KEY_A) as client:
            subject_id = ""

            def create_subject():
                nonlocal subject_id
                subject = client.subjects.create([video(c) for c in SUBJECT_CLIPS],
                                                 [transcript(c) for c in SUBJECT_CLIPS])
                subject_id = subject.id
                return subject.job

            figures["subject run"], figures["subject latency"] = timed_job(client, create_subject)
    finally:
        service.stop()
    service, restart = started(data_dir)
    figures["start"] = (figures["start"] + restart) / 2
    try:
        with Client(service.url, KEY_A) as client:
            for n in (1, 2):
                run, latency = timed_job(client, lambda: client.jobs.create(subject_id, video(DUB_CLIP),
                                                                            transcript(DUB_CLIP)))
                figures[f"dub {n} run"], figures[f"dub {n} latency"] = run, latency
    finally:
        service.stop()
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    add_json_option(parser)
    args = parser.parse_args()
    results: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for index in range(args.rounds):
            for warm_up in ((False, True) if index % 2 == 0 else (True, False)):
                figures = one_round(warm_up, Path(tmp) / str(index))
                results[warm_up].append(figures)
                print(f"round {index + 1}, warm-up {'on' if warm_up else 'off'}: "
                      + ", ".join(f"{name} {value:.2f}" for name, value in figures.items()), flush=True)
    print(f"\nmedians of {args.rounds} rounds, seconds (load average at the end "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print("| measure | warm-up off | warm-up on | on / off |")
    print("|---|---|---|---|")
    medians = []
    for name in MEASURES:
        off, on = (float(np.median([r[name] for r in results[w]])) for w in (False, True))
        print(f"| {name} | {off:.2f} | {on:.2f} | {on / off:.2f} |")
        medians.append({"measure": name, "off_s": off, "on_s": on, "on_over_off": on / off})
    save("service_warmup", {"medians": medians, "rounds": {"off": results[False], "on": results[True]}}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
