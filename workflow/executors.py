"""Executors: where a node's `execute(task)` runs. All return `concurrent.futures.Future`s.

- `serial` (default): in this process, one node at a time.
- `process`: a spawn-context process pool of `--jobs N` workers; when torch sees GPUs each
  worker is pinned to one through CUDA_VISIBLE_DEVICES.
- `ray` (extra `dexforge[ray]`): each node a Ray task (`num_gpus=1` for gpu stages when the
  cluster has GPUs), retried on worker death; retries are safe because publishing is atomic.

Workers import the stage by its module path and run it against the same store root.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import Future, ProcessPoolExecutor

from workflow.execute import Outcome, Task, execute, import_stage

EXECUTORS = ("serial", "process", "ray")


def _gpu_count() -> int:
    try:
        import torch
    except ImportError:
        return 0
    return torch.cuda.device_count()


class SerialExecutor:
    """Runs each task in this process when submitted."""

    jobs = 1

    def submit(self, task: Task) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(execute(task))
        except BaseException as e:  # engine errors (corrupt input, ...) surface via the future
            fut.set_exception(e)
        return fut

    def close(self) -> None:
        pass


def _init_worker(gpu_queue, threads: int) -> None:
    """Pin the worker to one GPU (before torch initialises CUDA) and share the CPU cores."""
    if gpu_queue is not None:
        os.environ["CUDA_VISIBLE_DEVICES"] = str(gpu_queue.get())
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))


class ProcessExecutor:
    """A pool of spawned worker processes; one GPU per worker where there are GPUs."""

    def __init__(self, jobs: int | None = None):
        gpus = _gpu_count()
        self.jobs = jobs or gpus or os.cpu_count() or 1
        ctx = multiprocessing.get_context("spawn")
        queue = None
        if gpus:
            queue = ctx.Queue()
            for i in range(self.jobs):
                queue.put(i % gpus)
        threads = max(1, (os.cpu_count() or 1) // self.jobs)
        self._pool = ProcessPoolExecutor(self.jobs, mp_context=ctx, initializer=_init_worker,
                                         initargs=(queue, threads))

    def submit(self, task: Task) -> Future:
        import_stage(task.stage_module, task.stage_name)  # fail here, not in a worker
        return self._pool.submit(execute, task)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """Each node a Ray task; starts a local Ray (`num_cpus=jobs`) unless one is initialised."""

    def __init__(self, jobs: int | None = None, max_retries: int = 3):
        try:
            import ray
        except ImportError:
            raise SystemExit("the ray executor needs Ray: pip install 'dexforge[ray]'") from None
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            path = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=True,
                     logging_level="WARNING", configure_logging=True,
                     runtime_env={"env_vars": {"PYTHONPATH": path}})
        self.jobs = int(ray.cluster_resources().get("CPU", 1))
        self._has_gpu = ray.cluster_resources().get("GPU", 0) > 0
        self._remote = ray.remote(num_cpus=1, max_retries=max_retries)(execute)
        # a fresh worker per GPU task: warp/CUDA state does not leak from one stage to the next
        self._remote_gpu = ray.remote(num_cpus=1, num_gpus=1, max_calls=1, max_retries=max_retries)(execute)

    def submit(self, task: Task) -> Future:
        import_stage(task.stage_module, task.stage_name)
        remote = self._remote_gpu if (task.gpu and self._has_gpu) else self._remote
        return remote.remote(task).future()

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()


def make_executor(name: str, jobs: int | None = None):
    """The executor called `name` (one of EXECUTORS)."""
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(jobs)
    if name == "ray":
        return RayExecutor(jobs)
    raise ValueError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")


__all__ = ["EXECUTORS", "Outcome", "ProcessExecutor", "RayExecutor", "SerialExecutor", "make_executor"]
