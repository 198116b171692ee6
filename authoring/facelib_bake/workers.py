"""Both cores for the bake: work in forked child processes.

The bake's heavy stages hold the GIL (SuperLU solves, numpy on 512² maps, scipy filters),
so threads do not help; forked children do, and inherit the factorisation, the mesh and
the displacements without pickling them. Only results travel back (pickled, through a
pipe): small dicts, findings, wrinkle regions.

Failure rules (a failed bake must leave an earlier package untouched): children ignore
SIGINT, so Ctrl-C reaches the parent alone; whatever leaves a `Workers` block early (an
exception in the parent or in a child, Ctrl-C, a child killed) terminates and joins every
child before the exception goes on, so none can still be writing into the package's
temporary directory when PackageWriter removes it. A child's exception is re-raised in the
parent (FaceLibError keeps its code); a child that dies without an answer is an error.

FACELIB_BAKE_JOBS=N sets how many processes share the per-map work (default: the cores
this process may run on); 1 runs everything in the parent, in the same order, for the same
bytes.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import traceback
from multiprocessing.connection import wait


def jobs() -> int:
    """Processes to use: FACELIB_BAKE_JOBS, else the cores this process may run on."""
    env = os.environ.get("FACELIB_BAKE_JOBS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class WorkerError(RuntimeError):
    """A child died or raised something that could not travel back."""


def one_blas_thread() -> None:
    """Set every BLAS this process has loaded to one thread (threadpoolctl: numpy's and scipy's
    OpenBLAS builds alike). A bake worker is one core's work: OpenBLAS's own threads would only
    oversubscribe the cores, and its idle threads spin (the wrinkle draw's small matrix products
    cost 2-3x the CPU with its default threads on a 2-core box). What OPENBLAS_NUM_THREADS=1 does
    at start, done after numpy has loaded; the limit stays for the process's life."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def _child(fn, conn):
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the parent's to handle
    one_blas_thread()
    try:
        try:
            fn(lambda item: conn.send(("item", item)))
            conn.send(("done", None))
        except BaseException as e:   # noqa: BLE001 - everything goes back to the parent
            try:
                conn.send(("error", e))
            except Exception:        # unpicklable: its text instead
                conn.send(("error", WorkerError(f"{type(e).__name__}: {e}\n{traceback.format_exc()}")))
    finally:
        conn.close()


class _Job:
    def __init__(self, ctx, fn, name):
        recv, send = ctx.Pipe(duplex=False)
        self.name = name
        self.proc = ctx.Process(target=_child, args=(fn, send), name=name, daemon=True)
        self.proc.start()
        send.close()
        self.conn = recv
        self.done = False

    def receive(self):
        """The next ('item'|'done', value) from the child; raises its error or its death."""
        try:
            kind, value = self.conn.recv()
        except (EOFError, OSError):
            self.proc.join()
            raise WorkerError(f"bake worker {self.name} died (exit code {self.proc.exitcode})") from None
        if kind == "error":
            raise value
        if kind == "done":
            self.done = True
            self.conn.close()
            self.proc.join()
        return kind, value

    def stop(self):
        if self.proc.is_alive():
            self.proc.terminate()
        self.proc.join()
        self.conn.close()


class Task:
    """fn() running in a forked child (or here, with one job): .result() waits for it."""

    def __init__(self, workers: "Workers", fn, name: str):
        self._job = self._value = None
        if workers.n > 1:
            self._job = workers._start(lambda send: send(fn()), name)
        else:
            self._value = fn()

    def result(self):
        if self._job is None:
            return self._value
        while not self._job.done:
            kind, value = self._job.receive()
            if kind == "item":
                self._value = value
        return self._value


class Workers:
    """with Workers() as ws: ws.start(fn) / ws.map(fn, items) — children stopped on exit."""

    def __init__(self, n: int | None = None):
        self.n = jobs() if n is None else max(1, int(n))
        self._ctx = mp.get_context("fork")
        self._jobs: list[_Job] = []

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, exc_type, exc, tb):
        for j in self._jobs:          # on success they have all finished; on error stop them
            j.stop()
        self._jobs.clear()
        return False

    def _start(self, fn, name) -> _Job:
        j = _Job(self._ctx, fn, name)
        self._jobs.append(j)
        return j

    def start(self, fn, name: str = "task") -> Task:
        """Run fn() beside the caller (in a child when more than one job)."""
        return Task(self, fn, name)

    def map(self, fn, items, name: str = "map"):
        """Yield (index, fn(item)) for every item, in the order they finish; each child takes
        the next item not yet taken when it is done with its last (a shared counter), so the
        children finish together however the items' costs vary (dealt round-robin, the ICT
        maps left one core idle ~0.9 s at the end)."""
        items = list(items)
        if self.n <= 1 or len(items) <= 1:
            for i, it in enumerate(items):
                yield i, fn(it)
            return
        k = min(self.n, len(items))
        taken = self._ctx.Value("l", 0)       # the next item's index, shared by the forked children

        def share(r):
            def run(send):
                while True:
                    with taken.get_lock():
                        i = taken.value
                        taken.value = i + 1
                    if i >= len(items):
                        return
                    send((i, fn(items[i])))
            return run

        running = [self._start(share(r), f"{name}-{r}") for r in range(k)]
        by_conn = {j.conn: j for j in running}
        while by_conn:
            for c in wait(list(by_conn)):
                j = by_conn[c]
                kind, value = j.receive()
                if kind == "item":
                    yield value
                else:
                    del by_conn[c]
