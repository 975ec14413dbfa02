"""Files an operator names (the configuration, the API keys, the encryption key, a capture
folder's documents, prints to match) that are a device, a FIFO or far too large: each is
refused at once with a message naming the file, instead of being read for ever (a config
symlinked to /dev/zero took 9 GB in 8 s) or blocking on a FIFO without a writer."""

from __future__ import annotations

import json
import os
import threading

import pytest
import yaml

from appliance.cli import main
from appliance.errors import BadInput, ConfigError
from appliance.service.keys import KeyFile
from appliance.storage.capture_folder import read_input_folder
from appliance.storage.encryption import read_key
from appliance.validation import read_limited
from tests.conftest import SMALL_RIG, deep_merge, private_state

ENDLESS = "/dev/zero"


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


def within(seconds: float, call) -> None:
    """Run ``call`` on a thread; fail if it has not returned in ``seconds``."""
    outcome: list[BaseException | None] = []

    def run() -> None:
        try:
            call()
            outcome.append(None)
        except BaseException as exc:  # handed back to the test
            outcome.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert outcome, f"still reading after {seconds} s"
    if outcome[0] is not None:
        raise outcome[0]


def test_the_bounded_read_takes_a_file_up_to_its_limit_and_refuses_the_rest(tmp_path, fifo):
    small = tmp_path / "small"
    small.write_bytes(b"x" * 100)
    assert read_limited(small, limit=100) == b"x" * 100
    with pytest.raises(OSError, match="larger than the 99 bytes"):
        read_limited(small, limit=99)
    for path in (ENDLESS, fifo, tmp_path):
        with pytest.raises(OSError, match="not a regular file"):
            within(5, lambda: read_limited(path, limit=1000))
    with pytest.raises(FileNotFoundError):
        read_limited(tmp_path / "absent", limit=10)


@pytest.mark.parametrize("source", ["endless", "fifo", "huge"])
def test_a_configuration_that_is_no_file_or_too_large_exits_2_naming_it(tmp_path, fifo, capsys, source):
    path = tmp_path / "config.yaml"
    if source == "huge":  # valid YAML, all comment
        path.write_text(yaml.safe_dump(deep_merge(SMALL_RIG, private_state(tmp_path))) + "#" * (2 * 1024 * 1024))
    else:
        path.symlink_to(ENDLESS if source == "endless" else fifo)
    codes: list[int] = []
    within(10, lambda: codes.append(main(["--config", str(path), "keys", "list"])))
    error = capsys.readouterr().err
    expected = "larger than" if source == "huge" else "not a regular file"
    assert codes == [2] and f"cannot read configuration {path}" in error and expected in error, error


def test_an_api_key_file_on_a_device_is_a_configuration_error(tmp_path):
    path = tmp_path / "api-keys.json"
    path.symlink_to(ENDLESS)
    with pytest.raises(ConfigError, match="cannot read API keys .*not a regular file"):
        within(5, KeyFile(path).entries)


def test_an_encryption_key_on_a_device_is_a_configuration_error(tmp_path):
    path = tmp_path / "store.key"
    path.symlink_to(ENDLESS)
    with pytest.raises(ConfigError, match="cannot read encryption key .*not a regular file"):
        within(5, lambda: read_key(path))


def test_a_capture_document_too_large_is_refused_naming_it(tmp_path):
    (tmp_path / "capture.json").write_text(json.dumps({"format": "x", "pad": " " * (17 * 1024 * 1024)}))
    with pytest.raises(BadInput, match="cannot read capture.json .*larger than"):
        read_input_folder(tmp_path)


def test_a_folder_s_light_table_on_a_fifo_is_refused(tmp_path, fifo):
    (tmp_path / "filenames.txt").write_text("a.png\nb.png\nc.png\n")
    (tmp_path / "light_directions.txt").symlink_to(fifo)
    # A FIFO is no file: the folder has no light table.
    with pytest.raises(BadInput, match="light_directions.txt"):
        within(5, lambda: read_input_folder(tmp_path))


def test_match_refuses_a_device_for_a_print(tmp_path, capsys):
    config = tmp_path / "config.yaml"
    config.write_text(yaml.safe_dump(deep_merge(SMALL_RIG, private_state(tmp_path))))
    codes: list[int] = []
    within(10, lambda: codes.append(main(["--config", str(config), "match", ENDLESS, ENDLESS])))
    error = capsys.readouterr().err
    assert codes and codes[0] != 0 and f"cannot read {ENDLESS}: not a regular file" in error, error
