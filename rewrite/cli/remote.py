"""``rewrite remote ...``: the HTTP service from the shell, through :mod:`rewrite.client`.

Imports only the client (httpx), never the pipeline. Records are printed as JSON on stdout,
progress bars go to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rewrite.cli.common import OVERWRITE_NOTE, CliContext, existing_file, read_text
from rewrite.cli.dub import DEBUG_KINDS, PERSON_HELP, VIDEO_SUFFIXES, alpha, seconds
from rewrite.errors import UserError
from rewrite.outputs import check_output, writable_dir


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite remote`` and its commands to the subcommands."""
    parser = sub.add_parser(
        "remote", help="talk to a running service from the shell",
        description="Talk to a running `rewrite serve` from the shell: upload footage as a subject, dub audio "
                    "files, follow and download jobs. Records are printed as JSON.")
    parser.add_argument("--url", default=os.environ.get("REWRITE_URL", "http://127.0.0.1:8000"),
                        help="the service (REWRITE_URL; default http://127.0.0.1:8000)")
    parser.add_argument("--api-key", default=os.environ.get("REWRITE_API_KEY"),
                        help="your API key (REWRITE_API_KEY)")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND", parser_class=type(parser))
    parser.set_defaults(func=lambda args, ctx: parser.print_help() or 2)

    subject = _group(commands, "subject", "subjects: footage of a person")
    create = subject.add_parser("create", help="upload footage and analyse it")
    create.add_argument("videos", nargs="+", type=existing_file, metavar="VIDEO")
    create.add_argument("--transcript", action="append", type=existing_file, metavar="FILE",
                        help="transcript of each video, in order (give it once per video, or not at all)")
    create.add_argument("--alignment", action="append", type=existing_file, metavar="FILE",
                        help="phone alignment (.TextGrid/.json) of each video, in order (once per video, or not at all), "
                             "used instead of aligning it")
    create.add_argument("--name", help="a name to recognise the subject by")
    create.add_argument("--person", metavar="WHO", help=PERSON_HELP)
    create.add_argument("--no-wait", action="store_true", help="return at once instead of waiting for the analysis")
    create.set_defaults(func=_asking_for_a_key(_subject_create))
    for name, func, help_text in (("show", _subject_show, "a subject with its coverage report"),
                                  ("delete", _subject_delete, "delete a subject and its footage")):
        command = subject.add_parser(name, help=help_text)
        command.add_argument("subject_id")
        command.set_defaults(func=_asking_for_a_key(func))
    subject.add_parser("list", help="your subjects").set_defaults(func=_asking_for_a_key(_subject_list))

    dub = commands.add_parser("dub", help="dub one audio file with a subject")
    dub.add_argument("subject_id")
    dub.add_argument("audio", type=existing_file)
    dub.add_argument("--transcript", type=existing_file, metavar="FILE", help="what is said in the audio")
    dub.add_argument("--alignment", type=existing_file, metavar="FILE",
                     help="phone alignment (.TextGrid/.json) of the audio, used instead of aligning it; not with --transcript")
    _dub_options(dub)
    dub.add_argument("--at", type=seconds, metavar="SECONDS",
                     help="insert mode: put the line into the --background edit from this time (the result is the edit)")
    dub.add_argument("--until", type=seconds, metavar="SECONDS", help="with --at: replace up to this time")
    dub.add_argument("-o", "--output", type=Path, metavar="OUT.mp4",
                     help=f"download the result here ({OVERWRITE_NOTE})")
    dub.set_defaults(func=_asking_for_a_key(_dub))

    batch = commands.add_parser("batch", help="dub many audio files with a subject")
    batch.add_argument("subject_id")
    batch.add_argument("audios", nargs="+", type=existing_file, metavar="AUDIO")
    batch.add_argument("--transcript", action="append", type=existing_file, metavar="FILE",
                       help="transcript of each audio file, in order (once per file, or not at all)")
    _dub_options(batch)
    batch.add_argument("--at", type=seconds, action="append", metavar="SECONDS",
                       help="one per audio, in order: every line goes into the --background edit at its time; one "
                            "job, one output (<edit stem>.mp4 in --output-dir)")
    batch.add_argument("--until", type=seconds, action="append", metavar="SECONDS",
                       help="with --at: one per audio, where each line's stretch ends")
    batch.add_argument("-o", "--output-dir", type=Path, metavar="DIR",
                       help=f"download the results here, named after the audio files ({OVERWRITE_NOTE})")
    batch.set_defaults(func=_asking_for_a_key(_batch))

    job = _group(commands, "job", "jobs: follow, cancel, download")
    show = job.add_parser("show", help="a job's state")
    show.add_argument("job_id")
    show.add_argument("--wait", action="store_true", help="wait until it ends")
    show.set_defaults(func=_asking_for_a_key(_job_show))
    listing = job.add_parser("list", help="your jobs, newest first")
    listing.add_argument("--state", help="comma-separated states (queued,running,succeeded,failed,canceled)")
    listing.add_argument("--subject", dest="subject_id")
    listing.add_argument("--batch", dest="batch_id")
    listing.add_argument("--limit", type=int, default=20)
    listing.set_defaults(func=_asking_for_a_key(_job_list))
    cancel = job.add_parser("cancel", help="cancel a job")
    cancel.add_argument("job_id")
    cancel.set_defaults(func=_asking_for_a_key(_job_cancel))
    download = job.add_parser("download", help="save a job's mp4, or an artifact with --artifact")
    download.add_argument("job_id")
    download.add_argument("output", type=Path, help=f"where to save it ({OVERWRITE_NOTE})")
    download.add_argument("--artifact", metavar="NAME", help="e.g. alignment.TextGrid, selection.json")
    download.set_defaults(func=_asking_for_a_key(_job_download))


def _group(commands: argparse._SubParsersAction, name: str, help_text: str) -> argparse._SubParsersAction:
    """A command group (``subject``, ``job``) whose bare name prints its own commands (exit 2)."""
    group = commands.add_parser(name, help=help_text, description=help_text)
    group.set_defaults(func=lambda args, ctx: group.print_help() or 2)
    return group.add_subparsers(title=f"{name} commands", metavar="COMMAND", parser_class=type(group))


def _dub_options(parser: argparse.ArgumentParser) -> None:
    """The options ``remote dub`` and ``remote batch`` share (those of :meth:`rewrite.client.Jobs.create`)."""
    parser.add_argument("--alpha", type=alpha, metavar="A",
                        help="selection weight of phoneme context vs lip shape in [0, 1] (default: measured)")
    parser.add_argument("--background", type=existing_file, metavar="VIDEO", help="background video to paste into")
    parser.add_argument("--background-of", metavar="JOB_ID",
                        help="reuse the background video of an earlier job (a long edit is uploaded once)")
    parser.add_argument("--debug-output", action="append", choices=DEBUG_KINDS, metavar="KIND",
                        help=f"also make a debug view (an artifact of the job): {', '.join(DEBUG_KINDS)} (repeatable)")
    parser.add_argument("--person", metavar="WHO", help=PERSON_HELP)
    parser.add_argument("--webhook-url", help="POSTed (signed) when each job ends")
    parser.add_argument("--no-wait", action="store_true", help="return at once instead of waiting")


def _asking_for_a_key(command: Callable[[argparse.Namespace, CliContext], int]) -> Callable[..., int]:
    """``command``, but a 401 when no key was given says how to give one (not how HTTP does it)."""
    def run(args: argparse.Namespace, ctx: CliContext) -> int:
        try:
            return command(args, ctx)
        except UserError as error:
            if getattr(error, "status", None) == 401 and not args.api_key:
                raise UserError("the service needs an API key: pass --api-key KEY or set REWRITE_API_KEY") from error
            raise

    return run


def _client(args: argparse.Namespace) -> Any:
    """A :class:`rewrite.client.Client` for ``--url``/``--api-key`` (imported late: the CLI starts fast)."""
    from rewrite.client import Client

    return Client(args.url, api_key=args.api_key)


def _print(record: dict[str, Any]) -> None:
    """Print a record as the service returned it, as JSON on stdout (scripts parse it)."""
    json.dump(record, sys.stdout, indent=1)
    sys.stdout.write("\n")


def _options(args: argparse.Namespace) -> dict[str, Any]:
    """The dub options given on the command line, as :meth:`rewrite.client.Jobs.create` takes them."""
    if args.person is not None:
        from rewrite.face.track import parse_person

        parse_person(args.person)  # a typo is an error here, not after the upload
    # `is not None`: --at 0 is a time (dub gives one number, batch a list of them)
    if (args.at is not None or args.until is not None) and args.background is None and args.background_of is None:
        raise UserError("--at/--until put the line into an edit: give the edit as --background EDIT.mp4")
    if args.until is not None and args.at is None:
        raise UserError("--until needs --at (where the line starts)")
    return {"alpha": args.alpha, "background": args.background, "debug": args.debug_output,
            "webhook_url": args.webhook_url, "person": args.person, "at": args.at, "until": args.until,
            "background_of": args.background_of}


def _transcripts(paths: list[Path] | None, files: list[Path], what: str) -> list[str] | None:
    """The ``--transcript`` files as text, checked against the number of ``files``."""
    if paths is None:
        return None
    if len(paths) != len(files):
        raise UserError(f"{len(paths)} --transcript for {len(files)} {what}; give one per file, in the same order, "
                        "or none")
    return [read_text(path) for path in paths]


def _check(job: Any) -> None:
    """Turn a job that ended badly into a one-line error (exit status 1)."""
    if job.state == "failed":
        raise UserError(f"job {job.id} failed: {job.error.message} ({job.error.code})")
    if job.state == "canceled":
        raise UserError(f"job {job.id} was canceled")


def _subject_create(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote subject create``: upload footage, wait for its analysis unless ``--no-wait``."""
    transcripts = _transcripts(args.transcript, args.videos, "videos")
    with _client(args) as client:
        subject = client.subjects.create(args.videos, transcripts=transcripts, alignments=args.alignment, name=args.name,
                                         person=args.person)
        if not args.no_wait:
            subject = client.subjects.wait(subject.id, progress=not ctx.quiet)
            _check(subject.job)
        _print(subject.raw)
    return 0


def _subject_show(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote subject show``: one subject's record."""
    with _client(args) as client:
        _print(client.subjects.get(args.subject_id).raw)
    return 0


def _subject_list(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote subject list``: your subjects (first 100)."""
    with _client(args) as client:
        _print({"items": [s.raw for s in client.subjects.list(limit=100).items]})
    return 0


def _subject_delete(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote subject delete``: delete a subject and its footage."""
    with _client(args) as client:
        client.subjects.delete(args.subject_id)
    return 0


def _dub(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote dub``: one dub job; waits and downloads to ``-o`` unless ``--no-wait``."""
    if args.output is not None:
        check_output(args.output, suffixes=VIDEO_SUFFIXES, what="-o", inputs=[args.audio, args.background])
    transcript = read_text(args.transcript) if args.transcript is not None else None
    with _client(args) as client:
        job = client.jobs.create(args.subject_id, args.audio, transcript, alignment=args.alignment, **_options(args))
        if not args.no_wait:
            job = client.jobs.wait(job.id, progress=not ctx.quiet)
            _check(job)
            if args.output is not None:
                client.jobs.download(job.id, args.output)
        _print(job.raw)
    return 0


def _batch(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote batch``: one job per audio file; downloads to ``--output-dir``; fails if any job did."""
    transcripts = _transcripts(args.transcript, args.audios, "audio files")
    if args.output_dir is not None:
        writable_dir(args.output_dir, what="--output-dir")
        stems = [audio.stem for audio in args.audios]
        if len(set(stems)) < len(stems):
            raise UserError("two audio files have the same name, so their results would overwrite each other in "
                            f"{args.output_dir}; rename one")
    with _client(args) as client:
        batch = client.batches.create(args.subject_id, args.audios, transcripts=transcripts, **_options(args))
        if not args.no_wait:
            batch = client.batches.wait(batch.id, progress=not ctx.quiet)
            if args.output_dir is not None:
                args.output_dir.mkdir(parents=True, exist_ok=True)
                edit = args.background.stem if args.background is not None else args.background_of
                stems = [edit] if args.at else [audio.stem for audio in args.audios]
                for stem, job in zip(stems, batch.jobs):
                    if job.state == "succeeded":
                        client.jobs.download(job.id, args.output_dir / f"{stem}.mp4")
        _print(batch.raw)
        failed = [job for job in batch.jobs if job.state != "succeeded"]
    if not args.no_wait and failed:
        raise UserError(f"{len(failed)} of {len(batch.jobs)} jobs did not succeed: "
                        + "; ".join(f"{j.id} {j.state}" + (f" ({j.error.message})" if j.error else "") for j in failed))
    return 0


def _job_show(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote job show``: a job's record (``--wait``: once it has ended)."""
    with _client(args) as client:
        job = client.jobs.wait(args.job_id, progress=not ctx.quiet) if args.wait else client.jobs.get(args.job_id)
        _print(job.raw)
    return 0


def _job_list(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote job list``: your jobs, filtered, newest first."""
    with _client(args) as client:
        page = client.jobs.list(state=args.state, subject_id=args.subject_id, batch_id=args.batch_id, limit=args.limit)
        _print({"items": [j.raw for j in page.items], "next_cursor": page.next_cursor})
    return 0


def _job_cancel(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote job cancel``: cancel a job."""
    with _client(args) as client:
        _print(client.jobs.cancel(args.job_id).raw)
    return 0


def _job_download(args: argparse.Namespace, ctx: CliContext) -> int:
    """``remote job download``: a job's result or one of its artifacts."""
    check_output(args.output, suffixes=() if args.artifact else VIDEO_SUFFIXES, what="output")
    with _client(args) as client:
        if args.artifact:
            client.jobs.artifact(args.job_id, args.artifact, args.output)
        else:
            client.jobs.download(args.job_id, args.output)
    print(args.output)
    return 0
