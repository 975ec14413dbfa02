"""Commands import only what they use: the web stack stays out of the others' processes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import subprocess_env

WEB_STACK = ("fastapi", "uvicorn", "starlette", "appliance.api")
# pyamg is the multigrid reference integrator: loaded only when that method is chosen.
NOT_FOR_THESE_COMMANDS = WEB_STACK + ("pyamg",)

# Runs the CLI's main() on each argument list in turn, then prints the modules loaded.
CHILD = """
import contextlib, io, json, sys
from appliance import cli
for argv in json.loads(sys.argv[1]):
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
    assert code == 0, (argv, code)
print(json.dumps(sorted(sys.modules)))
"""


def modules_loaded_by(*argvs: list[str], cwd, env: dict[str, str] | None = None) -> set[str]:
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(argvs)], capture_output=True, text=True,
                          cwd=cwd, env=subprocess_env(env), timeout=120)
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stdout.splitlines()[-1]))


def heavy(modules: set[str], names: tuple[str, ...]) -> list[str]:
    return sorted(m for m in modules if any(m == n or m.startswith(n + ".") for n in names))


def test_capture_and_reconstruct_never_import_the_web_stack_or_pyamg(tmp_path):
    # A small simulated rig keeps this quick; the command's modules are what matters.
    small = {"APPLIANCE_CAMERA__WIDTH": "160", "APPLIANCE_CAMERA__HEIGHT": "128",
             "APPLIANCE_RIG__PIXEL_PITCH_MM": "0.16", "APPLIANCE_STORE__PATH": str(tmp_path / "store")}
    captured = modules_loaded_by(["capture", "--out", "cap"], cwd=tmp_path, env=small)
    reconstructed = modules_loaded_by(["reconstruct", "cap", "--out", "res"], cwd=tmp_path, env=small)
    assert (tmp_path / "res" / "depth.npy").is_file()
    assert "appliance.commands.reconstruct" in reconstructed  # the child really ran it
    assert heavy(captured | reconstructed, NOT_FOR_THESE_COMMANDS) == []
    # The pipeline runs on scipy's compiled pocketfft and BLAS alone (appliance.pipeline.scipy_extension):
    # scipy.fft's and scipy.linalg's packages would bring scipy.special and numpy.f2py, 0.3 s.
    assert heavy(reconstructed, ("scipy", "numpy.f2py")) == sorted({"scipy.linalg._fblas",
                                                                  "scipy.fft._pocketfft.pypocketfft"} & reconstructed)


@pytest.mark.parametrize("command", ["leds", "emulate-leds", "reconstruct", "capture"])
def test_hardware_and_offline_commands_load_without_the_web_stack(command, tmp_path):
    modules = modules_loaded_by([command, "--help"], cwd=tmp_path)
    assert f"appliance.commands.{command.replace('-', '_')}" in modules
    assert heavy(modules, NOT_FOR_THESE_COMMANDS) == []


def test_help_lists_every_command_without_importing_any(tmp_path):
    modules = modules_loaded_by(["--help"], cwd=tmp_path)
    assert [m for m in modules if m.startswith("appliance.commands.")] == []
    assert heavy(modules, ("pydantic", "numpy")) == []


def test_reconstruct_help_needs_neither_numpy_nor_the_configuration(tmp_path):
    # reconstruct imports numpy, OpenCV, the pipeline and pydantic only once it runs, after it
    # has started NFIQ 2's model, which builds meanwhile.
    modules = modules_loaded_by(["reconstruct", "--help"], cwd=tmp_path)
    assert heavy(modules, ("numpy", "cv2", "scipy", "pydantic", "appliance.pipeline", "appliance.config")) == []
