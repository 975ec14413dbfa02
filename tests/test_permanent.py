"""Start-up objects of the CLI's own process are frozen out of garbage collection; callers of
``cli.main`` in a longer-lived process (this test run) keep their collector as it was."""

from __future__ import annotations

import gc
import subprocess
import sys

import pytest

from appliance import cli
from appliance.permanent import permanent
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
    assert gc.isenabled() and gc.get_freeze_count() == frozen
