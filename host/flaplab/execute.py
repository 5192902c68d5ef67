"""Run independent trials (one run directory each) serially or as Ray tasks.

    results = run_tasks([Task("ac-s0", fn, (args...)), ...], Backend("ray"), desc="sweep")

The one path `flaplab sweep`, `flaplab compare` and `make bench-optim` take. A task is a
module-level function and its (picklable) arguments; it does its own I/O in its run directory, so
what it returns is small (a summary row), and a task that finished is on disk even if the sweep
is killed after it.

Backends:
  serial        in this process, in order (the reference: a Ray run of the same tasks returns the
                same results, every trial being deterministic for its seed)
  ray           `ray.init()` embedded on this machine (a new local instance with `num_cpus` CPUs,
                never an instance someone else started), or `address=` a running cluster
                ("auto", "HOST:PORT", "ray://HOST:PORT")

A board is one resource: a task with `board=True` asks for the Ray custom resource "board" (one
unit), so a node started with `ray start --resources='{"board": 1}'` (the embedded instance
offers one when a task needs it) runs board trials one at a time while SIL trials run in parallel
on every CPU of the cluster. Every task takes one CPU and runs torch on one thread (so a trial's
numbers do not depend on how many run beside it).

A task that fails (FlaplabError, or on Ray any exception) does not stop the others: every task
runs, then the failures are reported together as one FlaplabError (the finished trials are on
disk; running the same command again runs only what is missing). Serially, an exception that is
not a FlaplabError (a bug) propagates with its traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from tqdm import tqdm

from .errors import FlaplabError

#: The Ray custom resource of a device: one unit per board.
BOARD_RESOURCE = "board"
#: Environment of every task process: one thread per trial, no interactive plotting backend.
TASK_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


@dataclass(frozen=True)
class Task:
    """One trial: `fn(*args)` with a name for progress and errors; `board` if it needs the board."""

    name: str
    fn: Callable[..., Any]
    args: tuple = ()
    board: bool = False


@dataclass(frozen=True)
class Backend:
    """Where tasks run (see the module docstring). num_cpus: CPUs of the embedded Ray instance
    (None: all of this machine's)."""

    kind: Literal["serial", "ray"] = "ray"
    address: str | None = None
    num_cpus: int | None = None

    def __post_init__(self):
        if self.kind not in ("serial", "ray"):
            raise FlaplabError(f"unknown backend {self.kind!r} (serial or ray)")
        if self.num_cpus is not None and self.num_cpus < 1:
            raise FlaplabError("the number of CPUs must be >= 1")
        if self.kind == "serial" and self.address:
            raise FlaplabError("a cluster address needs the ray backend, not serial")


@dataclass
class Failure:
    name: str
    message: str


def _one_thread() -> None:
    os.environ.update(TASK_ENV)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def call_task(fn: Callable[..., Any], args: tuple) -> Any:
    """What runs in the task's process (Ray worker or this one)."""
    _one_thread()
    return fn(*args)


def run_tasks(
    tasks: Sequence[Task],
    backend: Backend,
    progress: bool = True,
    desc: str = "trials",
    say: Callable[[str], None] | None = None,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """Run every task; their results in task order. Failures: see the module docstring.
    on_done(i, result): called in this process as each task finishes (in the order they finish),
    e.g. to write a summary after every trial; not for a failed task."""
    say = say or (lambda m: print(m, file=sys.stderr, flush=True))
    names = [t.name for t in tasks]
    if len(set(names)) != len(names):
        raise FlaplabError("two trials of the same name (the same run directory) in one sweep")
    bar = tqdm(total=len(tasks), desc=desc, unit="trial", disable=not progress, file=sys.stderr)
    results: list[Any] = [None] * len(tasks)
    failures: list[Failure] = []
    try:
        if backend.kind == "serial" or not tasks:
            for i, t in enumerate(tasks):
                try:
                    results[i] = call_task(t.fn, t.args)
                except FlaplabError as exc:
                    failures.append(Failure(t.name, str(exc)))
                else:
                    if on_done is not None:
                        on_done(i, results[i])
                bar.update(1)
                bar.set_postfix(last=t.name, refresh=False)
        else:
            _run_on_ray(tasks, backend, results, failures, bar, on_done)
    finally:
        bar.close()
    if failures:
        lines = "; ".join(f"{f.name}: {f.message}" for f in failures)
        done = len(tasks) - len(failures)
        raise FlaplabError(
            f"{len(failures)} of {len(tasks)} trials failed ({done} finished): {lines}"
        )
    return results


def _run_on_ray(tasks, backend: Backend, results, failures, bar, on_done=None) -> None:
    import ray  # noqa: PLC0415 (about a second, and only a Ray sweep needs it)

    started_here = not ray.is_initialized()
    if started_here:
        _init_ray(backend, needs_board=any(t.board for t in tasks))
    try:
        if any(t.board for t in tasks):
            have = ray.cluster_resources().get(BOARD_RESOURCE, 0.0)
            if have < 1:
                raise FlaplabError(
                    "this sweep has board trials, but no Ray node offers the 'board' resource: "
                    "start the node the board is plugged into with "
                    "`ray start --address ... --resources='{\"board\": 1}'`"
                )
        remote = ray.remote(call_task)
        pending = {}
        for i, t in enumerate(tasks):
            opts: dict[str, Any] = {"num_cpus": 1, "max_retries": 0}
            if t.board:
                opts["resources"] = {BOARD_RESOURCE: 1}
            pending[remote.options(**opts).remote(t.fn, t.args)] = i
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                try:
                    results[i] = ray.get(ref)
                    if on_done is not None:
                        on_done(i, results[i])
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                    message = (
                        str(cause)
                        if isinstance(cause, FlaplabError)
                        else f"crashed: {type(cause).__name__}: {cause}"
                    )
                    failures.append(Failure(tasks[i].name, message))
                except ray.exceptions.RayError as exc:
                    failures.append(Failure(tasks[i].name, f"{type(exc).__name__}: {exc}"))
                bar.update(1)
                bar.set_postfix(last=tasks[i].name, refresh=False)
    finally:
        if started_here:
            ray.shutdown()


def _init_ray(backend: Backend, needs_board: bool) -> None:
    import ray  # noqa: PLC0415 (about a second, and only a Ray sweep needs it)

    env = dict(TASK_ENV)
    if os.environ.get("FLAPLAB_ROOT"):
        env["FLAPLAB_ROOT"] = os.environ["FLAPLAB_ROOT"]
    kwargs: dict[str, Any] = {
        "runtime_env": {"env_vars": env},
        "log_to_driver": False,
        "logging_level": "warning",
    }
    try:
        if backend.address:
            ray.init(address=backend.address, **kwargs)
        else:
            ray.init(
                address="local",  # never join a cluster someone else started on this machine
                num_cpus=backend.num_cpus or os.cpu_count() or 1,
                resources={BOARD_RESOURCE: 1} if needs_board else None,
                include_dashboard=False,
                object_store_memory=128 * 1024 * 1024,
                **kwargs,
            )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = backend.address or "an embedded local instance"
        raise FlaplabError(f"cannot start Ray ({where}): {exc}") from None
