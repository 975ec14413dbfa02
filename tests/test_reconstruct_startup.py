"""What ``reconstruct`` arranges for its own process before its work: OpenBLAS without worker
threads, and NFIQ 2's model built in idle time only."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest

from appliance.interchange import nbis_engine
from tests.conftest import subprocess_env

# Sets up as reconstruct's run() does (as the CLI's own process or not), then loads what the
# pipeline loads and reports the environment and every OpenBLAS's thread count.
CHILD = """
import json, os, sys
from appliance import permanent
from appliance.commands.reconstruct import blas_on_one_thread
if sys.argv[1] == "own":
    permanent.own_process()
blas_on_one_thread()
import numpy, cv2
from appliance.reconstruction.run import run_pipeline
from threadpoolctl import threadpool_info
print(json.dumps({"variable": os.environ.get("OPENBLAS_NUM_THREADS"),
                  "threads": sorted({pool["num_threads"] for pool in threadpool_info()})}))
"""


def blas_of(mode: str, **environment: str) -> dict:
    env = {k: v for k, v in subprocess_env().items() if k != "OPENBLAS_NUM_THREADS"}
    done = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True,
                          env={**env, **environment}, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.skipif(os.cpu_count() == 1, reason="OpenBLAS starts no workers on one core")
def test_the_commands_own_process_runs_openblas_on_its_calling_thread():
    assert blas_of("own") == {"variable": "1", "threads": [1]}


def test_another_process_and_a_chosen_thread_count_are_left_alone():
    # cli.main called in a longer-lived process (a test run) must not change its children's environment.
    assert blas_of("not own")["variable"] is None
    assert blas_of("own", OPENBLAS_NUM_THREADS="2")["variable"] == "2"


@pytest.mark.skipif(not nbis_engine.AVAILABLE, reason="NIST's tools ship for x86-64 only")
@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_nfiq2s_model_builds_on_a_thread_that_only_takes_idle_time(monkeypatch):
    policies = []
    monkeypatch.setattr(nbis_engine, "_extractor", lambda with_nfiq2: policies.append(os.sched_getscheduler(0)))
    nbis_engine.prepare_nfiq2()
    for thread in threading.enumerate():
        if thread.name == "nfiq2-model":
            thread.join(timeout=30)
    assert policies == [os.SCHED_IDLE]
    assert os.sched_getscheduler(0) != os.SCHED_IDLE  # the caller keeps its priority
