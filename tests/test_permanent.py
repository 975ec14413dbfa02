"""Start-up objects of the CLI's own process are frozen out of garbage collection, and the
process ends without its teardown; callers of ``cli.main`` in a longer-lived process (this
test run) keep their collector as it was, and go on."""

from __future__ import annotations

import gc
import subprocess
import sys

import pytest

from appliance import cli
from appliance.permanent import exit_at_once, permanent
from tests.conftest import subprocess_env

CHILD = """
import gc
from appliance.permanent import own_process, permanent
own_process()
with permanent():
    collecting_inside = gc.isenabled()
    made = [[] for _ in range(1000)]
print(collecting_inside, gc.isenabled(), gc.get_freeze_count() >= 1000)
"""


def test_the_own_process_starts_without_collection_and_freezes_what_it_made():
    done = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=subprocess_env(),
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "True", "True"]


def test_another_process_keeps_its_collector():
    frozen = gc.get_freeze_count()
    with permanent():
        assert gc.isenabled()
    with pytest.raises(SystemExit):
        cli.main(["leds", "--help"])  # imports the command's module in this process
    exit_at_once(0)  # returns here: this test run goes on
    assert gc.isenabled() and gc.get_freeze_count() == frozen


ENDING = """
import atexit, sys
from appliance.permanent import exit_at_once, own_process
own_process()
atexit.register(lambda: print("torn down"))
print("written", end="")  # still in the buffer
sys.stderr.write("logged")
exit_at_once(3)
print("after the end")
"""


def test_the_own_process_ends_at_once_with_its_output_flushed():
    done = subprocess.run([sys.executable, "-c", ENDING], capture_output=True, text=True, env=subprocess_env(),
                          timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (3, "written", "logged")
