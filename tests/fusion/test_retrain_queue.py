"""The retraining worker every crane shares: a coalescing queue, results, a worker that dies."""

from __future__ import annotations

import copy
import os
import signal
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from cranesense.fusion.bank import MOVE_CHANNEL, FusionBank
from cranesense.fusion.loop import FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.fusion.retrain import (
    RetrainJob,
    RetrainQueue,
    RetrainResult,
    WorkerDied,
    _background_pool,
    background_niceness,
)
from cranesense.scenario import parse_faults
from cranesense.spec import load_crane

CRANE = load_crane()
KILL = 13  # a job with this many iterations kills the worker process


def canned(job: RetrainJob) -> RetrainResult:
    """A module-level trainer (it runs in the spawned worker): accepted, or the worker dies."""
    if job.iterations == KILL:
        os.kill(os.getpid(), signal.SIGKILL)
    return RetrainResult(job.model, 0.5, 0.1, np.zeros(6), job.iterations, 0.0, 1, 1)


def scheduling(job: RetrainJob) -> RetrainResult:
    """A trainer that reports the worker's scheduling policy and niceness as its iterations,
    how many cores it may run on and the highest of them as its train and validation counts."""
    policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else -1
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else {0}
    return RetrainResult(
        job.model, 0.5, 0.1, np.zeros(6), policy * 100 + os.nice(0), 0.0, len(cores), max(cores)
    )


def job(model, iterations=1):
    return RetrainJob(model=model, moves=[], nominal=np.ones(4), iterations=iterations)


def test_requests_coalesce_per_crane_and_the_newest_wins(tiny_model):
    release = threading.Event()
    ran = []

    def trainer(j):
        ran.append(j.iterations)
        release.wait(30)
        return canned(j)

    queue = RetrainQueue("thread", trainer)
    queue.submit(1, job(tiny_model, 10))
    deadline = time.monotonic() + 30
    while not ran and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ran == [10]  # crane 1's job runs; the next requests wait
    assert queue.submit(2, job(tiny_model, 20)) is False
    assert queue.submit(3, job(tiny_model, 30)) is False
    assert queue.submit(2, job(tiny_model, 21)) is True  # replaces crane 2's waiting one
    assert queue.waiting(2) and queue.waiting(3) and not queue.waiting(1)
    release.set()
    queue.wait(30)
    queue.close()
    assert ran == [10, 21, 30]  # one per crane, oldest crane first, crane 2's newest data
    done = dict(queue.poll())
    assert sorted(done) == [1, 2, 3]
    assert done[2].iterations == 21
    assert queue.poll() == []


def test_a_dead_worker_is_restarted_and_polling_never_waits(tiny_model):
    queue = RetrainQueue("process", canned)
    queue.start()
    queue.submit(1, job(tiny_model, KILL))
    queue.submit(2, job(tiny_model, 3))
    got = {}
    polls = 0
    deadline = time.monotonic() + 120
    while len(got) < 2 and time.monotonic() < deadline:
        got.update(queue.poll())  # the verdict path's call: it returns at once
        polls += 1
        time.sleep(0.02)
    queue.close()
    assert isinstance(got[1], WorkerDied)
    # the next crane's job ran on the restarted worker
    assert isinstance(got[2], RetrainResult) and got[2].iterations == 3
    assert queue.restarts == 1
    assert polls > 10  # the loop kept polling while the worker died and came back


def test_the_worker_runs_only_on_time_and_a_core_the_service_leaves(tiny_model):
    queue = RetrainQueue("process", scheduling)
    queue.start()
    queue.submit(1, job(tiny_model))
    queue.wait(120)
    got = dict(queue.poll())
    queue.close()
    policy, niceness = divmod(got[1].iterations, 100)
    assert niceness == min(19, os.nice(0) + 10)
    if hasattr(os, "SCHED_IDLE"):
        assert policy == os.SCHED_IDLE
    if hasattr(os, "sched_getaffinity"):
        ours = os.sched_getaffinity(0)
        # one core, the last of ours (the others stay the service's)
        assert (got[1].n_train, got[1].n_val) == (1, max(ours))


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE: Linux")
def test_the_worker_is_in_the_background_from_its_start_up_on():
    # the spawned interpreter imports for about two seconds before the pool's initializer
    # runs in it; its parent lowers it as it spawns, so those seconds take no CPU from the
    # service either: its policy, niceness and core are the background's at once
    pool, ready = _background_pool()
    try:
        (pid,) = pool._processes
        assert os.sched_getscheduler(pid) == os.SCHED_IDLE
        assert os.getpriority(os.PRIO_PROCESS, pid) == background_niceness()
        ours = os.sched_getaffinity(0)
        assert os.sched_getaffinity(pid) == ({max(ours)} if len(ours) > 1 else ours)
        assert ready.result(60.0) is True  # its start-up ends in a no-op
    finally:
        pool.shutdown(wait=True)


def test_a_result_from_the_shared_worker_is_swapped_in(tiny_model):
    class Better:
        calls = 0

        def __call__(self, j):
            Better.calls += 1
            return RetrainResult(copy.deepcopy(j.model), 0.7, 0.02, np.zeros(6), 5, 0.1, 2, 1)

    config = FusionConfig(
        retrain_mode="thread", epsilon=1.3, window=6, collect=4.0, retry_after=1e9
    )
    run = Plant(
        CRANE, parse_faults(["settlement=RL:0.008"]), model_rate=50.0, move_duration=4.0, seed=2
    ).run(40.0)
    samples = [
        replace(s, readings={**s.readings, MOVE_CHANNEL: (float(m),)})
        for s, m in zip(run.samples(), run.move, strict=True)
    ]
    bank = FusionBank(tiny_model, CRANE, config, trainer=Better())
    bank.start()
    kinds, versions = [], []
    for s in samples:
        (f,) = bank.fuse([8], [s])
        kinds += [e.kind for e in f.events]
        versions.append(f.model_version)
        if "retrain_started" in kinds and "accepted" not in kinds:
            bank.wait_retraining(10)  # the worker is fast; the loop would not wait in service
    bank.close()
    assert kinds[:4] == ["drift", "retrain_started", "accepted", "swapped"]
    assert Better.calls >= 1  # the same network drifts again after the swap: a second one
    assert versions[0] == 1 and versions[-1] == 1 + kinds.count("swapped") >= 2
    assert bank.cranes[8].model is not tiny_model


def test_waiting_for_the_worker_ends_when_it_has_started_or_cannot_start(tiny_model):
    q = RetrainQueue(trainer=canned)
    try:
        assert q.wait_ready(60.0)  # spawned, its imports done: its first job runs at once
        q.submit(1, job(tiny_model, 3))
        q.wait(60.0)
        assert [(k, r.iterations) for k, r in q.poll()] == [(1, 3)]
    finally:
        q.close()

    class NoWorker(RetrainQueue):
        def _new_pool(self):
            raise OSError("no processes left")

    q = NoWorker(trainer=canned)
    try:
        t0 = time.monotonic()
        assert q.wait_ready(30.0) and time.monotonic() - t0 < 10.0  # not the whole timeout
        q.submit(2, job(tiny_model))
        q.wait(10.0)
        assert [(k, type(r)) for k, r in q.poll()] == [(2, OSError)]
    finally:
        q.close()
