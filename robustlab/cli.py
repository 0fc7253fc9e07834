"""The ``robustlab`` command: run | train | eval | report | verify | replay | identify | list |
schema.

Bad input exits 2 and a fault of the surroundings (full disk, read-only folder, ...) exits 1,
each with one ``robustlab: error: ...`` line and no traceback (``--debug`` shows it).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from robustlab.agents.external.files import ExternalPolicyError
from robustlab.paths import PathEscapeError, UnsafeNameError, check_name, path_inside
from robustlab.plugins import PluginError
from robustlab.study.errors import RunFault, StudyError, fault_from_os_error

EXIT_BAD_INPUT = 2
_BAD_INPUT = (StudyError, UnsafeNameError, PathEscapeError, ExternalPolicyError, PluginError)
"""The errors that are bad input: one line, exit status 2."""
EXIT_FAULT = 1
"""A run stopped by a fault (:class:`RunFault`), or ``verify`` found something to recompute."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C or SIGTERM (128 + SIGINT, the shell's convention)."""
INTERRUPTED = (
    "interrupted: every finished cell and trained model is kept, and the same command resumes "
    "from them"
)


def _common_options() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--debug", action="store_true", help="on an error, show the full traceback too"
    )
    return common


def _study_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", help="a study file, e.g. studies/quickstart.toml")
    parser.add_argument(
        "--runs", default="runs", metavar="DIR", help="where run folders go (default: runs/)"
    )
    parser.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help="local: a process pool on this machine (default); ray: Ray tasks",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --executor ray: the cluster's address (default: start a local Ray instance)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: one per core; 1 runs everything in this process)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars (for logs)")
    parser.add_argument(
        "--restart",
        action="store_true",
        help="discard a run folder made by a different version of the study (deletes only "
        "robustlab's own files, in a folder holding robustlab's manifest)",
    )


def _no_train_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--no-train",
        action="store_true",
        help="never train: a model missing from the cache, or damaged there, is an error",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="robustlab",
        description="Robustness and sim-to-real studies of learned controllers.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = [_common_options()]

    run = sub.add_parser("run", help="plan, train, evaluate and report a study", parents=common)
    _study_options(run)
    _no_train_option(run)
    run.add_argument(
        "--reports", default="reports", metavar="DIR", help="where reports go (default: reports/)"
    )
    run.add_argument("--no-report", action="store_true", help="stop after the results")
    run.add_argument(
        "--dry-run",
        action="store_true",
        help="print what the run would cost (cells to train and evaluate, episodes, env-steps, "
        "wall time, peak memory per worker) and stop; writes nothing",
    )

    train = sub.add_parser(
        "train", help="train the study's agents that are not trained yet", parents=common
    )
    _study_options(train)

    evaluate = sub.add_parser(
        "eval", help="evaluate the trained agents (trains what is missing)", parents=common
    )
    _study_options(evaluate)
    _no_train_option(evaluate)

    report = sub.add_parser(
        "report", help="build reports/<study>/ from a run folder", parents=common
    )
    report.add_argument("run_dir", help="a run folder, e.g. runs/quickstart")
    report.add_argument(
        "--reports", default="reports", metavar="DIR", help="where reports go (default: reports/)"
    )

    verify = sub.add_parser(
        "verify",
        help="check a run folder's checksums; say what a rerun would recompute (changes nothing)",
        parents=common,
    )
    verify.add_argument("run_dir", help="a run folder, e.g. runs/quickstart")

    _replay_parser(sub, common)

    schema = sub.add_parser(
        "schema",
        help="print the study reference: a JSON Schema of study files (every key, type, "
        "default, unit), or with --markdown docs/reference.md",
        parents=common,
    )
    schema.add_argument(
        "--markdown", action="store_true", help="print the Markdown reference instead"
    )

    from robustlab.sysid.command import add_parser as add_identify_parser

    add_identify_parser(sub, common)

    listing = sub.add_parser(
        "list", help="list environments, perturbations, agents, studies", parents=common
    )
    listing.add_argument(
        "what",
        nargs="?",
        choices=["environments", "perturbations", "profiles", "agents", "studies"],
        help="one section only (default: all)",
    )
    listing.add_argument(
        "--studies-dir", default="studies", help="where to look for studies (default: studies/)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``robustlab`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        with _plain_warnings(), _terminate_as_interrupt():
            return _dispatch(args)
    except KeyboardInterrupt:
        if args.debug:
            raise
        return _fail(INTERRUPTED, EXIT_INTERRUPTED)
    except _BAD_INPUT as error:
        if args.debug:
            raise
        return _fail(str(error), EXIT_BAD_INPUT)
    except RunFault as fault:
        if args.debug:
            raise
        return _fail(str(fault), EXIT_FAULT)
    except BrokenPipeError:
        # The reader of our output went away (`robustlab list | head`): not a fault of the run.
        # Point stdout at devnull so that the interpreter's final flush does not fail again.
        with suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as error:
        if args.debug:
            raise
        return _fail(str(fault_from_os_error(error, "access")), EXIT_FAULT)


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "list":
        from robustlab.listing import print_listing

        print_listing(args.what, Path(args.studies_dir))
        return 0
    if args.command == "schema":
        from robustlab.schema import reference_markdown, schema_json

        sys.stdout.write(reference_markdown() if args.markdown else schema_json())
        return 0
    if args.command == "report":
        return _report(args)
    if args.command == "verify":
        return _verify(args)
    if args.command == "replay":
        return _replay(args)
    if args.command == "identify":
        from robustlab.sysid.command import IdentifyInputError, run

        try:
            return run(args)
        except (IdentifyInputError, ValueError) as error:
            if args.debug:
                raise
            return _fail(str(error), EXIT_BAD_INPUT)
    return _run(args)


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (a scheduler's or ``kill``'s stop) ends the command as Ctrl-C does: workers
    stopped, finished work kept, one line. Only the main thread can take signals."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _fail(message: str, status: int) -> int:
    print(f"robustlab: error: {message}", file=sys.stderr)
    return status


@contextmanager
def _plain_warnings() -> Iterator[None]:
    """robustlab's own warnings as ``robustlab: warning: ...`` lines, without source lines."""
    from robustlab.study.competence import CompetenceWarning
    from robustlab.study.spec import BudgetWarning
    from robustlab.study.store import IntegrityWarning
    from robustlab.wrappers.horizon import HorizonWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        ours = IntegrityWarning | HorizonWarning | CompetenceWarning | BudgetWarning
        if issubclass(category, ours):
            print(f"robustlab: warning: {message}", file=sys.stderr)
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def _run(args: argparse.Namespace) -> int:
    from robustlab.pipeline import run_stages
    from robustlab.study.cost import estimate_cost
    from robustlab.study.executors import default_workers
    from robustlab.study.runner import open_study

    if getattr(args, "dry_run", False):
        from robustlab.study.spec import load_study

        cost = estimate_cost(load_study(args.study), args.runs, args.workers or default_workers())
        print(cost.describe())
        return 0
    run = open_study(
        args.study,
        runs_root=args.runs,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        quiet=args.quiet,
        restart=args.restart,
        train_missing=not getattr(args, "no_train", False),
    )
    if args.command == "run":
        workers = run.executor.workers if args.executor == "ray" else None
        cost = estimate_cost(run.spec, args.runs, workers or args.workers or default_workers())
        print(cost.summary(), flush=True)
    stages = ["train"]
    if args.command in ("eval", "run"):
        stages += ["evaluate", "search", "worst_case", "collect"]
    if args.command == "run" and not args.no_report:
        stages.append("report")
    out = run_stages(run, stages, getattr(args, "reports", "reports"))
    if out is not None:
        print(f"report: {out / 'index.html'}")
    print(f"results: {run.run_dir}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from robustlab.report import build_report
    from robustlab.study import store

    run_dir = Path(args.run_dir)
    try:
        manifest = store.read_manifest(run_dir)
    except store.DamagedManifest as error:
        raise StudyError(str(run_dir), "", f"damaged run folder ({error})") from None
    if manifest is None:
        raise StudyError(str(run_dir), "", f"not a run folder (no {store.MANIFEST})")
    for name in (store.EPISODES, store.CURVES):
        problem = store.parquet_problem(run_dir / name)
        if problem not in (None, "missing"):
            raise StudyError(
                str(run_dir / name),
                "",
                f"damaged ({problem}); rerun `robustlab eval` on the study to rebuild it",
            )
    out = build_report(run_dir, path_inside(args.reports, check_name(manifest["study"])))
    print(f"report: {out / 'index.html'}")
    return 0


def _replay_parser(sub, common: list[argparse.ArgumentParser]) -> None:
    replay = sub.add_parser(
        "replay",
        help="re-run one evaluation episode exactly; write its trace (CSV) and a plot (PNG)",
        parents=common,
    )
    replay.add_argument("run_dir", help="a run folder, e.g. runs/limits")
    replay.add_argument("--agent", required=True, help="the agent's name in the study")
    replay.add_argument(
        "--condition",
        required=True,
        help="\"nominal\", a sweep's name or a search's name (its probes)",
    )
    replay.add_argument("--level", type=float, default=None, help="the sweep level or probe")
    replay.add_argument(
        "--level-2", type=float, default=None, help="the second level of a two-factor sweep"
    )
    replay.add_argument(
        "--episode", type=int, required=True, help="episode index (reset seed [eval] seed + E)"
    )
    replay.add_argument(
        "--seed", type=int, default=None, help="training seed (default: the agent's first)"
    )
    replay.add_argument(
        "--candidate",
        default=None,
        help="a worst case's candidate: worst (default) or nearest (its nearest breaking one)",
    )
    replay.add_argument(
        "--out", default=None, metavar="DIR", help="where to write (default: RUN_DIR/replays/)"
    )


def _replay(args: argparse.Namespace) -> int:
    from robustlab.study.replay import replay

    result = replay(
        args.run_dir,
        args.agent,
        args.condition,
        args.episode,
        level=args.level,
        level_2=args.level_2,
        seed=args.seed,
        out=args.out,
        candidate=args.candidate,
    )
    m = result.measures
    if m["success"] is None:
        outcome = "no success defined for this env"
    else:
        outcome = "success" if m["success"] else f"failure ({m['failure']})"
    print(f"replayed: return {m['return']:g}, {m['length']} steps, {outcome}")
    if result.recorded is None:
        print("recorded: no row for this episode in episodes.parquet (nothing to compare)")
    elif result.mismatches:
        print(f"trace: {result.files['csv']}\nplot: {result.files['png']}")
        return _fail(
            "the replay differs from episodes.parquet (" + "; ".join(result.mismatches) + "); "
            "the run was made by a different robustlab or its files were changed",
            EXIT_FAULT,
        )
    else:
        print("recorded: equal to episodes.parquet (return, length, success, failure)")
    print(f"trace: {result.files['csv']}")
    print(f"plot: {result.files['png']}")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from robustlab.study.runner import verify_run

    run_dir = Path(args.run_dir)
    findings = verify_run(run_dir)
    damaged = [f for f in findings if f.damaged]
    for finding in damaged:
        print(f"damaged {finding.kind}: {finding.path}: {finding.problem} -> {finding.action}")
    missing: dict[str, int] = {}
    for finding in findings:
        if not finding.damaged:
            missing[finding.action] = missing.get(finding.action, 0) + 1
    for action, count in missing.items():
        print(f"missing: {count} file(s) -> {action}")
    if not findings:
        print(f"{run_dir}: intact and complete; a rerun recomputes nothing")
        return 0
    print(
        f"{run_dir}: {len(damaged)} damaged, {len(findings) - len(damaged)} missing; "
        "nothing was changed (a rerun of the study quarantines and recomputes them)"
    )
    return EXIT_FAULT


if __name__ == "__main__":
    sys.exit(main())
