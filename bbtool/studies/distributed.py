"""Many independent runs in chunks: serially, or on a dask.distributed cluster.

A *study* (``bbtool sweep``, ``atlas``, ``montecarlo``, the studies of ``compare``) is N
independent runs,
numbered 0 .. N-1, and a **chunk function**

    ``function(argument, start, stop) -> {column name: ndarray of length stop - start}``

that computes the runs ``start .. stop-1`` (one batch of :mod:`bbtool.sim.batch`, so a
chunk amortizes its start-up).  The chunk function must be

* a module-level function (it is pickled to the workers) whose ``argument`` is a
  picklable description of the whole study (e.g. a frozen dataclass);
* *pure*: its rows depend on ``argument`` and the run indices only -- never on which
  runs share the chunk, on the chunk size or on the worker.  Per-run randomness comes
  from the seed and the run's index, e.g. ``numpy.random.default_rng([seed, k])`` for
  run ``k``; a batch integration is per-member deterministic
  (:func:`bbtool.sim.batch.simulate_batch`);
* returning the same column names and dtypes (float, int, bool) for every chunk.

:class:`Study` bundles it with the study's name, its number of runs, ``config``, a
JSON-able *full* configuration (everything the rows depend on; checkpoints are
identified by its hash) and its default chunk size.  :func:`run_study` splits the runs
into chunks, runs them on an executor and returns the columns of all runs in index
order; :func:`iter_study` yields them chunk by chunk in index order, for reductions
that never hold all runs.  How is one frozen :class:`RunOptions` (chunk size, executor,
checkpoint, resume, progress callbacks), the ``options`` argument of every study.

Executors are ``concurrent.futures.Executor`` objects, all used through ``submit``:
:class:`SerialExecutor` (the default: each chunk at once, in this process, base
install), a ``concurrent.futures.ProcessPoolExecutor``, and :class:`DaskExecutor` (dask's
``Client.get_executor()``; ``workers=N``: a ``LocalCluster`` of N worker processes on
127.0.0.1; ``scheduler=ADDRESS``: a running ``dask scheduler``; needs the extra
``bbtool[distributed]``, imported only then).  A few chunks per worker are in flight at
a time, so memory stays bounded.  Because the rows are pure functions of the run
indices, the results are bit for bit the same for every executor and chunk size (on
machines with the same numpy build and CPU features).

Checkpoints (``RunOptions(checkpoint=DIR)``): ``DIR/manifest.json`` holds the study's
name, runs, full configuration and its SHA-256; every finished chunk is written atomically as
``DIR/runs-<start>-<stop>.npz`` as soon as it arrives (nothing else is kept in memory).
``resume=True`` skips the runs of the chunks found there (whatever chunk size wrote
them) and refuses a directory written for another configuration.  A study killed
mid-way (SIGTERM, Ctrl-C, a dead worker) and resumed gives the same bits.

Faults: a worker that dies costs only its chunks, which the dask scheduler runs again
elsewhere; a chunk function that raises is reported as :class:`ChunkError` with the run
indices of the chunk.  A study checks its inputs (grids, spreads, the design) before
any chunk is dispatched, so a chunk fails only for what a run itself meets.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, CancelledError, Executor, Future, wait
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, fields, is_dataclass, replace
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial

from ..base.errors import BBToolError

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "Study",
    "RunOptions",
    "ChunkStatus",
    "ChunkError",
    "CheckpointError",
    "ClusterError",
    "SerialExecutor",
    "DaskExecutor",
    "Checkpoint",
    "ChunkProgress",
    "describe",
    "config_hash",
    "chunk_ranges",
    "iter_study",
    "run_study",
    "terminate_as_interrupt",
]

#: Runs per chunk unless told otherwise: a batch this size costs a few seconds, keeps the
#: per-chunk overhead (task dispatch, loop set-up) small, and gives a cluster enough
#: chunks to balance (see ``benchmarks/bench_distributed.py``).
DEFAULT_CHUNK_SIZE = 256

#: Seconds to wait for a dask scheduler before giving up.
CONNECT_TIMEOUT = 3.0

#: Seconds to wait for a first worker to join a scheduler that has none.
WORKER_TIMEOUT = 10.0

#: Largest number of local worker processes (``workers=N``; each is a Python process of
#: about 100 MB: more than the cores of any machine this runs on).
MAX_WORKERS = 64

_MANIFEST = "manifest.json"
_FORMAT = "bbtool-checkpoint-1"
_ADDRESS = re.compile(r"(?:(tcp|tls|ucx|ws|wss)://)?([^\s/:]+|\[[0-9a-fA-F:]+\]):(\d+)")
#: The entry of a chunk file that names its runs [start, stop].
_RUNS_KEY = "__runs__"
#: The entry of a chunk file that holds the configuration hash of its study.
_HASH_KEY = "__config_hash__"
_CHUNK_FILE = re.compile(r"^runs-(\d{12})-(\d{12})\.npz$")


class ChunkError(BBToolError):
    """A chunk function raised: the message names the chunk's run indices."""


class CheckpointError(BBToolError):
    """A checkpoint directory that cannot be used (a file, another configuration, ...)."""


class ClusterError(BBToolError):
    """No dask cluster: dask missing, a scheduler that cannot be reached, bad worker count."""


@dataclass(frozen=True)
class Study:
    """N independent runs computed chunk by chunk (see the module docstring).

    Attributes
    ----------
    name : str
        What kind of study ("sweep", "montecarlo"); written to checkpoints.
    runs : int
        Number of runs N, indexed 0 .. N-1.
    function : callable
        The chunk function ``function(argument, start, stop) -> columns`` (module level).
    argument : object
        Passed to ``function``; picklable.
    config : mapping
        JSON-able full configuration; its hash identifies the study's checkpoints.
    chunk_size : int
        Runs per chunk unless ``RunOptions.chunk_size`` says otherwise.
    """

    name: str
    runs: int
    function: Callable[[Any, int, int], Mapping[str, np.ndarray]]
    argument: Any
    config: Mapping[str, Any]
    chunk_size: int = DEFAULT_CHUNK_SIZE

    def __post_init__(self) -> None:
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise BBToolError(f"a study needs an integer number of runs >= 1, got {self.runs!r}")
        object.__setattr__(self, "chunk_size", _check_chunk_size(self.chunk_size))

    @property
    def hash(self) -> str:
        """Identifies the study's results: its name, runs, configuration and the bbtool
        version that computes them (another version may integrate differently)."""
        return config_hash(
            {"study": self.name, "runs": self.runs, "config": self.config, "bbtool": _version()}
        )


@dataclass(frozen=True)
class ChunkStatus:
    """Progress of a study, after each chunk: what a progress display needs.

    Attributes
    ----------
    chunks_done, chunks_total : int
        Chunks finished (resumed included) and in all.
    runs_done, runs_total : int
        Runs finished (resumed included) and in all.
    runs_resumed : int
        Runs read from the checkpoint.
    elapsed : float
        Wall time since the study started [s].
    """

    chunks_done: int
    chunks_total: int
    runs_done: int
    runs_total: int
    runs_resumed: int
    elapsed: float

    @property
    def rate(self) -> float:
        """Runs computed (not resumed) per second of wall-clock time."""
        computed = self.runs_done - self.runs_resumed
        return computed / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def eta(self) -> float:
        """Seconds left at the current rate (inf before the first computed chunk)."""
        rate = self.rate
        return (self.runs_total - self.runs_done) / rate if rate > 0 else math.inf


@dataclass(frozen=True)
class RunOptions:
    """How a study's runs are executed: the one ``options`` argument of every study
    (:func:`bbtool.studies.sweep.run_sweep`, :func:`bbtool.studies.atlas.run_atlas`,
    :func:`bbtool.studies.montecarlo.run_montecarlo`,
    :func:`bbtool.studies.compare.compare_designs`).  None of it changes a result bit.

    Attributes
    ----------
    chunk_size : int, optional
        Runs per chunk, one batch integration and one task (default: the study's own).
    executor : concurrent.futures.Executor, optional
        Where the chunks run: None (serially, in this process), a
        ``concurrent.futures.ProcessPoolExecutor``, a :class:`DaskExecutor` (a dask
        ``LocalCluster`` or a running scheduler, entered here if it is not yet), or any
        executor whose workers can unpickle the chunk function.  An executor passed in is
        not shut down here, except a :class:`DaskExecutor` that this call connected.
    checkpoint : path, optional
        Directory of finished chunks (:class:`Checkpoint`).
    resume : bool
        Continue ``checkpoint``: skip its finished runs.
    progress : callable, optional
        Called with the fraction of the runs done, from 0 to 1, after each chunk.
    on_chunk : callable, optional
        Called with a :class:`ChunkStatus` after each chunk (e.g. a :class:`ChunkProgress`).


    Examples
    --------
    The rows do not depend on the chunking:

    >>> import numpy as np
    >>> from bbtool.studies.scenarios import Scenario
    >>> from bbtool.studies.sweep import run_sweep
    >>> grid = dict(r0=[-0.1, 0.1], theta0=[0.1])
    >>> whole = run_sweep(Scenario(), **grid).table()
    >>> parts = run_sweep(Scenario(), **grid, options=RunOptions(chunk_size=1)).table()
    >>> all(np.array_equal(whole[k], parts[k], equal_nan=True) for k in whole)
    True
    """

    chunk_size: int | None = None
    executor: Executor | None = None
    checkpoint: os.PathLike | str | None = None
    resume: bool = False
    progress: Callable[[float], None] | None = None
    on_chunk: Callable[[ChunkStatus], None] | None = None

    def __post_init__(self) -> None:
        if self.chunk_size is not None:
            object.__setattr__(self, "chunk_size", _check_chunk_size(self.chunk_size))
        if self.executor is not None and not isinstance(self.executor, Executor):
            raise BBToolError(
                "executor must be a concurrent.futures.Executor (e.g. a DaskExecutor or a "
                f"ProcessPoolExecutor), got {type(self.executor).__name__}"
            )
        if not isinstance(self.resume, bool | np.bool_):
            raise BBToolError(f"resume must be True or False, got {self.resume!r}")
        if self.resume and self.checkpoint is None:
            raise CheckpointError("resume needs a checkpoint directory (the checkpoint to "
                                  "continue)", parameter=("resume", "checkpoint"))
        for name in ("progress", "on_chunk"):
            if getattr(self, name) is not None and not callable(getattr(self, name)):
                raise BBToolError(f"{name} must be callable, got {getattr(self, name)!r}")


    def part(self, name: str) -> RunOptions:
        """These options for the study ``name`` of a command that runs several: its
        checkpoint is the subdirectory ``name`` of ``checkpoint`` (created now, with
        the directory, if missing).

        Parameters
        ----------
        name : str
            The study's name, e.g. ``"sweep-lqr"``.

        Returns
        -------
        RunOptions
            The options, with the study's checkpoint directory.
        """
        if self.checkpoint is None:
            return self
        parent = _directory_name(self.checkpoint)
        if not os.path.exists(parent) and os.path.isdir(os.path.dirname(os.path.abspath(parent))):
            os.mkdir(parent)
        return replace(self, checkpoint=os.path.join(parent, name))


def _options(options: RunOptions | None) -> RunOptions:
    if options is None:
        return RunOptions()
    if not isinstance(options, RunOptions):
        raise BBToolError(
            f"options must be a bbtool.studies.distributed.RunOptions, got "
            f"{type(options).__name__}"
        )
    return options


# -- configuration ---------------------------------------------------------------------------
def describe(obj: Any) -> Any:
    """A JSON-able description of a configuration object: dataclasses by their fields,
    complex numbers as [real, imag], tuples and arrays as lists, floats exact.

    Parameters
    ----------
    obj : object
        A configuration: dataclasses, numbers, strings, sequences, mappings, arrays.

    Returns
    -------
    object
        Its JSON-able description.
    """
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: describe(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): describe(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return [describe(v) for v in obj.tolist()]
    if isinstance(obj, list | tuple):
        return [describe(v) for v in obj]
    if isinstance(obj, bool | str) or obj is None:
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, complex | np.complexfloating):
        return [float(obj.real), float(obj.imag)]
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else repr(value)
    if isinstance(obj, Polynomial):
        return {"polynomial": describe(obj.coef), "domain": describe(obj.domain)}
    from ..paper.references import Reference

    if isinstance(obj, Reference):  # by its public attributes (caches start with "_")
        derived = getattr(obj, "derived_attributes", ())  # computed from the others
        public = {
            k: v for k, v in vars(obj).items() if not k.startswith("_") and k not in derived
        }
        return {"reference": type(obj).__name__, **describe(public)}
    raise BBToolError(f"cannot describe a {type(obj).__name__} in a study's configuration")


def _canonical(config: Any) -> str:
    return json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _version() -> str:
    from .. import __version__

    return __version__


def config_hash(config: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of ``config``.

    Parameters
    ----------
    config : object
        A JSON-able configuration (:func:`describe`).

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    return hashlib.sha256(_canonical(config).encode()).hexdigest()


def chunk_ranges(runs: int, chunk_size: int, done: Iterable[tuple[int, int]] = ()):
    """The (start, stop) chunks of runs 0 .. runs-1 not covered by ``done``: every gap
    between finished ranges cut into pieces of at most ``chunk_size``.

    Parameters
    ----------
    runs : int
        Number of runs.
    chunk_size : int
        Largest chunk.
    done : iterable of (int, int)
        The (start, stop) ranges already finished.

    Returns
    -------
    list of (int, int)
        The ranges still to run, in order.

    Examples
    --------
    >>> chunk_ranges(10, 4, done=[(4, 6)])
    [(0, 4), (6, 10)]
    """
    ranges, position = [], 0
    for start, stop in sorted(done) + [(runs, runs)]:
        while position < start:
            ranges.append((position, min(position + chunk_size, start)))
            position = ranges[-1][1]
        position = max(position, stop)
    return ranges


def _check_study(study: Any) -> None:
    if not isinstance(study, Study):
        raise BBToolError(
            f"study must be a bbtool.studies.distributed.Study, got {type(study).__name__}")


def _check_chunk_size(chunk_size: int) -> int:
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int | np.integer):
        raise BBToolError(f"chunk size must be an integer >= 1, got {chunk_size!r}")
    if chunk_size < 1:
        raise BBToolError(f"chunk size must be an integer >= 1, got {chunk_size}")
    return int(chunk_size)


# -- running one chunk ------------------------------------------------------------------------
def run_chunk(function, argument, start: int, stop: int) -> dict[str, np.ndarray]:
    """Call a chunk function and check its columns; any failure becomes a ChunkError."""
    try:
        columns = {k: np.asarray(v) for k, v in function(argument, start, stop).items()}
    except Exception as exc:  # noqa: BLE001 - reported with the chunk's run indices
        raise ChunkError(_chunk_failure(start, stop, exc),
                         parameter=getattr(exc, "parameter", None)) from exc
    for name, values in columns.items():
        if values.shape[:1] != (stop - start,):
            raise ChunkError(
                f"runs {start}..{stop - 1}: column {name!r} has {values.shape[:1]} rows, "
                f"expected {stop - start}"
            )
    return columns


def _chunk_failure(start: int, stop: int, exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"the chunk of runs {start}..{stop - 1} failed: {type(exc).__name__}: {text}"


class SerialExecutor(Executor):
    """A ``concurrent.futures.Executor`` that runs each call at once, in this process, when
    it is submitted (the default executor of a study)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        """Call ``fn`` with the arguments now; a finished Future of its result or error.

        Parameters
        ----------
        fn : callable
            The function.
        *args, **kwargs
            Its arguments.

        Returns
        -------
        concurrent.futures.Future
            A finished future.
        """
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - handed over in the future, as any executor
            future.set_exception(exc)
        return future


class DaskExecutor(Executor):
    """A ``concurrent.futures.Executor`` on a dask.distributed cluster: dask's
    ``Client.get_executor()`` (extra ``bbtool[distributed]``, imported only on connecting).

    The cluster is connected on entering (``with DaskExecutor(workers=2) as executor:``,
    re-entrant: several studies inside share one cluster) and closed on leaving it or on
    :meth:`shutdown`; a study given one that is not connected connects it for its run.

    Parameters
    ----------
    workers : int, optional
        Start a ``LocalCluster`` of this many worker processes (one thread each) on
        127.0.0.1, closed on exit.
    scheduler : str, optional
        Address of a running ``dask scheduler`` (``tcp://HOST:PORT`` or ``HOST:PORT``).
    connect_timeout : float
        Seconds to wait for the scheduler before a :class:`ClusterError`.
    """

    def __init__(
        self,
        workers: int | None = None,
        scheduler: str | None = None,
        *,
        connect_timeout: float = CONNECT_TIMEOUT,
    ) -> None:
        if (workers is None) == (scheduler is None):
            raise ClusterError("give either a number of workers or a scheduler address")
        if workers is not None and (
            isinstance(workers, bool)
            or not isinstance(workers, int | np.integer)
            or not 1 <= workers <= MAX_WORKERS
        ):
            raise ClusterError(
                f"the number of workers must be an integer from 1 to {MAX_WORKERS}, got "
                f"{workers!r}"
            )
        workers = None if workers is None else int(workers)
        if scheduler is not None:
            scheduler = _scheduler_address(scheduler)
        self.requested, self.scheduler = workers, scheduler
        self.connect_timeout = connect_timeout
        self.cluster = self.client = self._executor = None
        self._depth = 0  # re-entrant: "with executor:" around several studies keeps one cluster

    @property
    def workers(self) -> int:
        """Worker threads of the cluster (at least 1)."""
        if self.client is None:
            return self.requested or 1
        return max(1, sum(self.client.nthreads().values()))

    def __enter__(self) -> DaskExecutor:
        self._depth += 1
        if self.client is not None:
            return self
        try:
            self._connect()
        except BaseException:
            self._depth -= 1
            raise
        return self

    def submit(self, fn, /, *args, **kwargs) -> Future:
        """Run ``fn`` with the arguments on the cluster (connected: inside ``with``).

        Parameters
        ----------
        fn : callable
            A picklable function.
        *args, **kwargs
            Its arguments (picklable).

        Returns
        -------
        concurrent.futures.Future
            The future of its result.
        """
        if self._executor is None:
            raise ClusterError("a DaskExecutor runs tasks once connected: use it in a with block")
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Close the client and the local cluster (the tasks still running are lost).

        Parameters
        ----------
        wait, cancel_futures : bool
            Not used: as ``concurrent.futures.Executor.shutdown`` takes them, but the close
            always waits for the client and cancels what still runs.
        """
        self._depth = 0
        self._close()

    def _connect(self) -> None:
        try:
            import logging

            from distributed import Client, LocalCluster
        except ImportError:
            raise ClusterError(
                "workers and scheduler need dask.distributed: "
                "pip install 'bbtool[distributed]'", parameter=("workers", "scheduler"),
            ) from None
        logging.getLogger("distributed").setLevel(logging.ERROR)
        if self.scheduler is None:
            try:
                os.getcwd()
            except OSError:  # the worker processes would fail to start, with tracebacks
                raise ClusterError(
                    "the working directory no longer exists, so no worker process can start "
                    "in it; cd to a directory that exists"
                ) from None
        else:
            _probe_scheduler(self.scheduler, self.connect_timeout)
        try:
            if self.scheduler is None:
                import tempfile

                # the workers' scratch space (and its lock files) in a directory of this
                # run's own, removed on close, not left behind in the temporary directory
                self._scratch = tempfile.mkdtemp(prefix="bbtool-dask-")
                import dask

                with dask.config.set({"temporary-directory": self._scratch}):
                    self.cluster = LocalCluster(
                        local_directory=self._scratch,
                        n_workers=self.requested,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address="127.0.0.1:0",  # loopback only, any free port
                        silence_logs=logging.ERROR,
                    )
                self.client = Client(self.cluster)
            else:
                self.client = Client(self.scheduler, timeout=self.connect_timeout)
            self._executor = self.client.get_executor(pure=False)
        except (OSError, TimeoutError) as exc:
            self._close()
            where = self.scheduler or "a local cluster"
            raise ClusterError(
                f"cannot reach the dask scheduler at {where} within {self.connect_timeout:g} s "
                f"({type(exc).__name__}); start one with 'dask scheduler --host 127.0.0.1' "
                "and give its address, e.g. tcp://127.0.0.1:8786"
            ) from None
        if self.scheduler is not None and not self.client.nthreads():
            try:
                self.client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
            except (OSError, TimeoutError):
                self._close()
                raise ClusterError(
                    f"the dask scheduler at {self.scheduler} has no workers (none joined "
                    f"within {WORKER_TIMEOUT:g} s); start one with 'dask worker "
                    f"{self.scheduler}'"
                ) from None

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth <= 0:
            self._depth = 0
            self._close()

    def _close(self) -> None:
        for part in (self.client, self.cluster):
            if part is not None:
                try:
                    part.close()
                except Exception:  # noqa: BLE001 - closing after a failure: best effort
                    pass
        self.client = self.cluster = self._executor = None
        scratch, self._scratch = getattr(self, "_scratch", None), None
        if scratch is not None:
            import shutil

            shutil.rmtree(scratch, ignore_errors=True)


def _scheduler_address(address: str) -> str:
    if not isinstance(address, str):
        raise ClusterError(f"scheduler address must be a text HOST:PORT, got {address!r}")
    text = address.strip()
    match = _ADDRESS.fullmatch(text)
    if not match or not 0 < int(match.group(3)) < 65536:
        raise ClusterError(
            f"scheduler address must be HOST:PORT or tcp://HOST:PORT, e.g. "
            f"tcp://127.0.0.1:8786; got {address!r}"
        )
    if match.group(1) not in (None, "tcp"):
        raise ClusterError(
            f"scheduler address {text}: only tcp:// schedulers are supported ({match.group(1)}:// "
            "needs security or transport settings that bbtool does not pass)"
        )
    return text if match.group(1) else f"tcp://{text}"


def _probe_scheduler(address: str, timeout: float) -> None:
    """Refuse, within ``timeout`` seconds, an address where no dask scheduler answers.

    A dask server sends its handshake (a frame header: two little-endian uint64, the
    message length and the number of frames) as soon as a connection opens; an HTTP
    server or a socket that never answers sends nothing, and dask's own connect would
    then wait for ever.
    """
    import socket

    match = _ADDRESS.fullmatch(address)
    host, port = match.group(2).strip("[]"), int(match.group(3))
    deadline = time.monotonic() + timeout
    hint = (
        "start one with 'dask scheduler --host 127.0.0.1' and give its address, e.g. "
        "tcp://127.0.0.1:8786"
    )
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            header = b""
            while len(header) < 16:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                sock.settimeout(left)
                part = sock.recv(16 - len(header))
                if not part:
                    break
                header += part
    except TimeoutError:
        raise ClusterError(
            f"no dask scheduler answers at {address}: something listens there but sent no "
            f"dask handshake within {timeout:g} s; {hint}"
        ) from None
    except OSError as exc:
        raise ClusterError(
            f"cannot reach the dask scheduler at {address} within {timeout:g} s "
            f"({exc.strerror or type(exc).__name__}); {hint}"
        ) from None
    length = int.from_bytes(header[:8], "little") if len(header) == 16 else 0
    frames = int.from_bytes(header[8:16], "little") if len(header) == 16 else 0
    if not (0 < length < 1 << 24 and 0 < frames < 64):
        raise ClusterError(f"what listens at {address} is not a dask scheduler; {hint}")


# -- checkpoints ------------------------------------------------------------------------------
class Checkpoint:
    """A directory of finished chunks and the manifest of the study that wrote them.

    Parameters
    ----------
    directory : path
        The checkpoint directory (created if missing).
    study : Study
        The study whose chunks it holds.
    resume : bool
        Reuse the chunks of a directory written by the same study (else the directory must
        hold none).

    Raises
    ------
    CheckpointError
        A directory of another study, or chunks found without ``resume``.
    """

    def __init__(self, directory: os.PathLike | str, study: Study, *, resume: bool) -> None:
        _check_study(study)
        self.directory = _directory_name(directory)
        self.study = study
        shown = self.directory
        if os.path.exists(self.directory) and not os.path.isdir(self.directory):
            raise CheckpointError(
                f"checkpoint {shown} is a file, not a directory; give a directory "
                "(created if missing)"
            )
        manifest_path = os.path.join(self.directory, _MANIFEST)
        existing = os.path.isdir(self.directory) and os.listdir(self.directory)
        if existing and not os.path.isfile(manifest_path):
            raise CheckpointError(
                f"checkpoint directory {shown} is not empty and holds no bbtool checkpoint "
                f"({_MANIFEST}); give an empty or new directory"
            )
        if existing and not resume:
            raise CheckpointError(
                f"checkpoint directory {shown} already holds a checkpoint; pass resume=True "
                "to continue it, or give an empty or new directory",
                parameter=("resume=True",),
            )
        self.manifest = {
            "format": _FORMAT,
            "study": study.name,
            "runs": study.runs,
            "config": study.config,
            "bbtool_version": _version(),
            "config_hash": study.hash,
        }
        self.exists = bool(existing)
        if self.exists:
            self._check_manifest(manifest_path)
        else:
            parent = os.path.dirname(os.path.abspath(self.directory))
            if not os.path.isdir(parent):
                raise CheckpointError(
                    f"cannot create checkpoint directory {shown}: {parent} is not a directory"
                )

    def create(self) -> None:
        """Create the directory and write the manifest (once the study starts)."""
        if self.exists:
            return
        try:
            os.makedirs(self.directory, exist_ok=True)
        except OSError as exc:
            raise CheckpointError(
                f"cannot create checkpoint directory {self.directory}: {exc.strerror}"
            ) from None
        from ..files.io import write_json

        write_json(os.path.join(self.directory, _MANIFEST), self.manifest)
        self.exists = True

    def _check_manifest(self, path: str) -> None:
        try:
            with open(path, encoding="utf-8") as handle:
                found = json.load(handle)
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"cannot read the checkpoint manifest {path}: {exc}") from None
        if not isinstance(found, dict) or found.get("format") != _FORMAT:
            raise CheckpointError(f"{path} is not a bbtool checkpoint manifest ({_FORMAT})")
        if found.get("bbtool_version") != _version():
            raise CheckpointError(
                f"checkpoint directory {self.directory} was written by bbtool "
                f"{found.get('bbtool_version', 'before 0.2.0')}, this is bbtool {_version()}: "
                "its chunks may differ from what this version computes; give another directory"
            )
        if found.get("config_hash") != self.study.hash or found.get("study") != self.study.name:
            differ = _differences(found.get("config", {}), self.study.config)
            if found.get("runs") != self.study.runs:
                differ.insert(0, "runs")
            what = f" (differs in {', '.join(differ[:6])})" if differ else ""
            raise CheckpointError(
                f"checkpoint directory {self.directory} was written for another "
                f"configuration{what}; resume it with the options that wrote it, or give "
                "another directory"
            )

    def finished(self) -> list[tuple[int, int]]:
        """The (start, stop) ranges of the chunks on disk, checked not to overlap.

        Returns
        -------
        list of (int, int)
            The ranges, sorted.
        """
        ranges = []
        for name in os.listdir(self.directory) if self.exists else ():
            match = _CHUNK_FILE.match(name)
            if match:
                ranges.append((int(match.group(1)), int(match.group(2))))
        ranges.sort()
        position = 0
        for start, stop in ranges:
            if start < position or stop <= start or stop > self.study.runs:
                raise CheckpointError(
                    f"checkpoint directory {self.directory} holds overlapping or out-of-range "
                    f"chunks (runs {start}..{stop - 1}); give a new directory"
                )
            position = stop
        return ranges

    def _path(self, start: int, stop: int) -> str:
        return os.path.join(self.directory, f"runs-{start:012d}-{stop:012d}.npz")

    def write(self, start: int, stop: int, columns: Mapping[str, np.ndarray]) -> None:
        """Write one chunk atomically (a temporary file moved into place).

        Parameters
        ----------
        start, stop : int
            The chunk's runs ``start`` to ``stop - 1``.
        columns : mapping of str to ndarray
            The chunk's columns, ``stop - start`` rows each.
        """
        from ..files.io import _atomic_open

        with _atomic_open(self._path(start, stop), binary=True) as handle:
            marks = {
                _RUNS_KEY: np.array([start, stop], dtype=np.int64),
                _HASH_KEY: np.array(self.study.hash),
            }
            np.savez(handle, **marks, **columns)

    def read(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """The columns of one chunk, checked: a readable archive that names the runs of its
        file name and holds ``stop - start`` rows in every column, else CheckpointError
        (a truncated, corrupt, renamed or foreign file is refused, never merged).

        Parameters
        ----------
        start, stop : int
            The chunk's runs ``start`` to ``stop - 1``.

        Returns
        -------
        dict of str to ndarray
            The chunk's columns.
        """
        path = self._path(start, stop)

        def refused(what: str) -> CheckpointError:
            return CheckpointError(f"{what}; delete that file to compute its runs again")

        try:
            with np.load(path, allow_pickle=False) as data:
                columns = {name: data[name] for name in data.files}
        except Exception as exc:  # noqa: BLE001 - BadZipFile, EOFError, zlib.error, ...
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise refused(f"cannot read checkpoint chunk {path} ({type(exc).__name__}: "
                          f"{reason[:120]})") from None
        runs = columns.pop(_RUNS_KEY, None)
        study = columns.pop(_HASH_KEY, None)
        if study is None or study.shape != () or str(study) != self.study.hash:
            raise refused(f"checkpoint chunk {path} was not written for this checkpoint's "
                          "configuration (another study's chunk?)")
        if runs is None or runs.shape != (2,) or runs.tolist() != [start, stop]:
            found = "no run range" if runs is None else f"runs {runs.ravel().tolist()[:2]}"
            raise refused(f"checkpoint chunk {path} holds {found}, not runs {start}..{stop - 1} "
                          "as its name says")
        for name, values in columns.items():
            if values.shape[:1] != (stop - start,):
                raise refused(f"checkpoint chunk {path}: column {name!r} has "
                              f"{values.shape[:1]} rows, not {stop - start}")
        return columns


def _directory_name(directory) -> str:
    try:
        return os.fspath(directory)
    except TypeError:
        raise CheckpointError(f"checkpoint must be a directory name, got {directory!r}") from None


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted names of the entries in which two configurations differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += _differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [prefix.rstrip(".") or "config"]


# -- progress ---------------------------------------------------------------------------------
class ChunkProgress:
    """A progress line on a terminal (chunks done, runs/s, ETA) and a closing throughput line.

    Both go to ``stream`` (stderr) and only when it is a terminal (``enabled=None``), as
    :class:`bbtool.studies.sweep.ProgressBar` does: stdout and piped stderr stay clean.

    Parameters
    ----------
    label : str
        Printed at the start of the line.
    stream : file-like, optional
        Where the line is written (default ``sys.stderr``).
    enabled : bool, optional
        Write the line (None: only on a terminal).
    """

    def __init__(self, label: str, stream=None, enabled: bool | None = None) -> None:
        self.label, self.stream = label, stream or sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled, self.status, self.last = enabled, None, -math.inf

    def __call__(self, status: ChunkStatus) -> None:
        self.status = status
        now = time.monotonic()
        finished = status.chunks_done == status.chunks_total
        if not self.enabled or (now - self.last < 0.25 and not finished):
            return
        self.last = now
        eta = "--" if math.isinf(status.eta) else f"{status.eta:.0f} s"
        line = (
            f"{self.label}: chunk {status.chunks_done}/{status.chunks_total}, "
            f"{status.runs_done}/{status.runs_total} runs, {status.rate:.0f} runs/s, ETA {eta}"
        )
        # one terminal line, never wrapped (a wrapped line would not be overwritten)
        import shutil

        width = max(10, shutil.get_terminal_size((80, 24)).columns - 1)
        self.stream.write(f"\r{line[:width].ljust(min(width, len(line) + 2))}")
        self.stream.flush()

    def abandon(self) -> None:
        """End the progress line of a study that stopped (an error, Ctrl-C): no
        throughput line, which would read like a normal finish."""
        if self.enabled and self.status is not None:
            self.stream.write("\n")
            self.stream.flush()

    def close(self) -> None:
        """Write the closing throughput line (runs, resumed runs, time, runs/s)."""
        status = self.status
        if not self.enabled or status is None:
            return
        resumed = f" ({status.runs_resumed} from the checkpoint)" if status.runs_resumed else ""
        self.stream.write(
            f"\n{self.label}: {status.runs_done} runs{resumed} in {status.elapsed:.1f} s, "
            f"{status.rate:.1f} runs/s\n"
        )
        self.stream.flush()


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (in the main thread), so a
    terminated study closes its cluster and leaves a checkpoint that resumes cleanly.

    A Python handler of SIGTERM installed before (the command line's, which raises a
    KeyboardInterrupt of its own kind so that the exit status is 143, not Ctrl-C's 130)
    is called instead."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        if callable(previous):  # e.g. bbtool's own, which exits with status 143
            previous(signum, frame)
        raise KeyboardInterrupt

    previous = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# -- the driver -------------------------------------------------------------------------------
def _parallelism(executor: Executor) -> int:
    """How many chunks the executor runs at once (1 for the serial one)."""
    if isinstance(executor, SerialExecutor):
        return 1
    if isinstance(executor, DaskExecutor):
        return executor.workers
    return int(getattr(executor, "_max_workers", None) or os.cpu_count() or 1)


def _outcome(future: Future, start: int, stop: int) -> dict[str, np.ndarray]:
    """The columns of a finished chunk; a lost worker or a cancelled task as bbtool errors."""
    try:
        return future.result()
    except (ChunkError, KeyboardInterrupt):
        raise
    except CancelledError:
        raise ClusterError(
            f"the cluster cancelled the chunk of runs {start}..{stop - 1} (scheduler gone?)"
        ) from None
    except Exception as exc:  # noqa: BLE001 - the executor's own failure (a dead worker, ...)
        if type(exc).__name__ == "KilledWorker":  # dask: every worker that ran it died
            raise ChunkError(
                f"the chunk of runs {start}..{stop - 1} killed every worker that ran it ({exc})"
            ) from None
        raise ChunkError(_chunk_failure(start, stop, exc)) from exc


def _dispatch(executor: Executor, study: Study, ranges) -> Iterator[tuple[int, int, dict]]:
    """Submit the chunks (a few per worker in flight, so memory stays bounded) and yield
    ``(start, stop, columns)`` as they finish."""
    pending = list(reversed(ranges))
    workers = _parallelism(executor)
    in_flight = 1 if workers == 1 and isinstance(executor, SerialExecutor) else 2 * workers + 2
    running: dict[Future, tuple[int, int]] = {}

    def submit() -> None:
        start, stop = pending.pop()
        future = executor.submit(run_chunk, study.function, study.argument, start, stop)
        running[future] = (start, stop)

    try:
        while pending or running:
            while pending and len(running) < in_flight:
                submit()
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for future in sorted(finished, key=running.get):
                start, stop = running.pop(future)
                yield start, stop, _outcome(future, start, stop)
    finally:
        for future in running:
            future.cancel()


def _session(executor: Executor | None):
    """A context that gives the executor to run on: a serial one by default; a
    :class:`DaskExecutor` is entered (connected) for the run, any other is used as is."""
    if executor is None:
        return nullcontext(SerialExecutor())
    if isinstance(executor, DaskExecutor):
        return executor
    return nullcontext(executor)


class _Tally:
    """Chunks and runs done, reported to ``options.progress`` and ``options.on_chunk``."""

    def __init__(self, study: Study, options: RunOptions, done, todo) -> None:
        self.options, self.runs = options, study.runs
        self.resumed = sum(stop - start for start, stop in done)
        self.total = len(done) + len(todo)
        self.chunks, self.runs_done = len(done), self.resumed
        self.begin = time.monotonic()

    def add(self, start: int, stop: int) -> None:
        self.chunks += 1
        self.runs_done += stop - start
        self.report()

    def report(self) -> None:
        status = ChunkStatus(self.chunks, self.total, self.runs_done, self.runs, self.resumed,
                             time.monotonic() - self.begin)  # fmt: skip
        if self.options.progress is not None:
            self.options.progress(status.runs_done / status.runs_total)
        if self.options.on_chunk is not None:
            self.options.on_chunk(status)


def iter_study(
    study: Study, options: RunOptions | None = None
) -> Iterator[tuple[int, int, dict[str, np.ndarray]]]:
    """Yield ``(start, stop, columns)`` for every chunk, in run-index order.

    Parameters
    ----------
    study : Study
    options : RunOptions, optional
        Chunk size, executor, checkpoint and resume, progress callbacks (default: the
        study's chunk size, serially, no checkpoint).

    Raises
    ------
    ChunkError, CheckpointError, ClusterError
    """
    _check_study(study)
    options = _options(options)
    size = study.chunk_size if options.chunk_size is None else options.chunk_size
    store = None
    if options.checkpoint is not None:
        store = Checkpoint(options.checkpoint, study, resume=options.resume)
    done = store.finished() if store is not None else []
    for start, stop in done:  # every chunk on disk checked before any run is computed
        store.read(start, stop)
    todo = chunk_ranges(study.runs, size, done)
    tally = _Tally(study, options, done, todo)
    order = sorted(done + todo)
    position = 0
    held: dict[int, tuple[int, dict | None]] = {start: (stop, None) for start, stop in done}
    names: list = []  # the column names of the first chunk: every chunk has the same

    def ready():
        nonlocal position
        while position < len(order) and order[position][0] in held:
            start = order[position][0]
            stop, columns = held.pop(start)
            position += 1
            columns = columns if columns is not None else store.read(start, stop)
            if not names:
                names.extend(sorted(columns))
            elif sorted(columns) != names:
                raise CheckpointError(
                    f"the chunk of runs {start}..{stop - 1} has the columns "
                    f"{', '.join(sorted(columns)) or 'none'}, the others {', '.join(names)}: "
                    "the checkpoint holds a chunk of another study; give a new directory"
                )
            yield start, stop, columns

    with _session(options.executor) as executor:
        if store is not None:
            store.create()
        tally.report()
        yield from ready()
        for start, stop, columns in _dispatch(executor, study, todo):
            if store is not None:
                store.write(start, stop, columns)
                columns = None  # streamed to disk: read back when its turn comes
            held[start] = (stop, columns)
            tally.add(start, stop)
            yield from ready()
    yield from ready()


def run_study(study: Study, options: RunOptions | None = None) -> dict[str, np.ndarray]:
    """The columns of all runs in index order (see :func:`iter_study`).

    Parameters
    ----------
    study : Study
        The study.
    options : RunOptions, optional
        How it runs (default :class:`RunOptions`).

    Returns
    -------
    dict of str to ndarray
        The columns, one row per run.
    """
    pieces = [columns for _, _, columns in iter_study(study, options)]
    return {name: np.concatenate([p[name] for p in pieces]) for name in pieces[0]}
