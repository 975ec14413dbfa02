"""Start-up time and memory of the ``appliance`` commands, as whole processes.

Every command runs as a fresh ``python -m appliance ...`` process, interleaved with a bare
interpreter (``python -c pass``) timed in the same run, so that the figures are the time
and memory a command costs over Python itself. ``reconstruct`` also runs on a simulated
capture (1.3 MP by default), and its wall time is split into the steps the command times
on its main thread (its JSON report's ``command_s``): start-up (its ``--help`` over the
bare interpreter), configuration, the pipeline's imports, reading, the pipeline,
NFIQ 2 (quality) and writing; the rest is the process's exit and whatever no step holds.
``--baseline PATH`` times the ``reconstruct`` of another checkout of the project (for
example a worktree of main) in the same runs, through ``PYTHONPATH``. The capture has no
``truth/`` (a real one has none) unless ``--with-truth``, and the processes share a
bytecode cache, as an installed wheel has, unless ``--from-source``.

    python -m bench.startup [--repeats 7] [--size 1.3] [--baseline ../main] [--with-truth] [--from-source]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Megapixels -> (width, height, pixel pitch mm), as in bench.reconstruct (not imported:
# this process stays light so it does not compete with the ones it times).
SIZES = {"0.3": (640, 480, 0.04), "1.3": (1280, 1024, 0.02), "5": (2592, 1944, 0.01)}

HELP_COMMANDS = {
    "--help": ["--help"],
    "reconstruct --help": ["reconstruct", "--help"],
    "capture --help": ["capture", "--help"],
    "leds --help": ["leds", "--help"],
    "emulate-leds --help": ["emulate-leds", "--help"],
    "serve --help": ["serve", "--help"],
}


def timed_process(arguments: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float, float, str]:
    """Wall seconds, CPU seconds (user + system), peak resident MB and standard output of one process.

    The child is reaped with ``wait4`` so that its own peak memory is read (Linux:
    ``ru_maxrss`` in KB); the output goes to a file, which needs no reader meanwhile. It runs
    in ``cwd``, a folder without the project, so that ``PYTHONPATH`` chooses the checkout.
    """
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        started = time.perf_counter()
        process = subprocess.Popen(arguments, stdout=out, stderr=err, env=env, cwd=cwd, text=True)
        _, status, usage = os.wait4(process.pid, 0)
        elapsed = time.perf_counter() - started
        process.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if process.returncode != 0:
            raise RuntimeError(f"{' '.join(arguments)} exited {process.returncode}: {err.read().strip()}")
        return elapsed, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, out.read()


def make_capture(folder: Path, size: str, env: dict[str, str], *, with_truth: bool) -> Path:
    """A simulated capture; without ``with_truth`` its ``truth/`` goes, as a real capture has none
    (``reconstruct`` would read it, compare with it and copy it into the results)."""
    width, height, pitch = SIZES[size]
    env = {**env, "APPLIANCE_CAMERA__WIDTH": str(width), "APPLIANCE_CAMERA__HEIGHT": str(height),
           "APPLIANCE_RIG__PIXEL_PITCH_MM": str(pitch), "APPLIANCE_STORE__PATH": str(folder / "store")}
    capture = folder / "capture"
    subprocess.run([sys.executable, "-m", "appliance", "capture", "--out", str(capture)], env=env, cwd=folder,
                   check=True, stdout=subprocess.DEVNULL)
    if not with_truth:
        shutil.rmtree(capture / "truth")
    return capture


def child_environment(work: Path, *, from_source: bool) -> dict[str, str]:
    """The timed processes' environment: by default with a bytecode cache of their own in
    ``work`` (filled by a warm-up run), as an installed wheel has its ``.pyc`` files; with
    ``from_source`` as this shell has it (``PYTHONDONTWRITEBYTECODE`` compiles every
    module of the project from source at every start)."""
    env = dict(os.environ)
    if not from_source:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(work / "bytecode")
    return env


STEP_NAMES = {
    "start-up": "start-up: the CLI and the command's module (its --help over python)",
    "config": "configuration (pydantic)",
    "import": "the pipeline's imports (frames decoding meanwhile)",
    "read": "reading: waiting for the frames after that",
    "pipeline": "pipeline (reconstruct: its stages and their glue)",
    "quality": "NFIQ 2 and the verdict: waiting after the writes",
    "write": "writing and syncing the results folder",
    "rest": "the rest (exit, and what no step holds)",
}


def reconstruct_steps(wall: float, bare: float, start_up: float, report: dict) -> dict[str, float]:
    """One ``reconstruct`` process's wall seconds split into ``STEP_NAMES``'s steps.

    A checkout whose command does not time its pipeline (older ones) has its stages'
    sum there instead, and the pipeline's glue falls into the rest.
    """
    stages = sum(report["timings_s"].values())
    steps = {"start-up": start_up, **report["command_s"]}
    steps.setdefault("pipeline", stages)
    steps["rest"] = wall - bare - sum(steps.values())
    steps["outside the stages"] = wall - stages
    steps["outside the stages, over python"] = wall - bare - stages
    # NFIQ 2 scores the print: neither an import, nor reading, nor writing. Its model builds
    # in idle time from the start and the print is scored beside the writes; what is left is
    # the wait after them, taken out here (its CPU still shares the cores with every step).
    steps["  less NFIQ 2's wait: imports, reading, writing"] = wall - bare - stages - steps.get("quality", 0.0)
    steps["stages"] = stages
    if "quality" in report.get("background_s", {}):
        steps["NFIQ 2 and the verdict on their thread, from the pipeline's end"] = report["background_s"]["quality"]
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs of every command (medians are printed)")
    parser.add_argument("--size", choices=sorted(SIZES), default="1.3", help="megapixels of the reconstructed capture")
    parser.add_argument("--baseline", type=Path, help="another checkout whose reconstruct is timed alongside")
    parser.add_argument("--with-truth", action="store_true",
                        help="keep the simulated capture's truth/ (read, compared and copied by reconstruct)")
    parser.add_argument("--from-source", action="store_true",
                        help="no bytecode cache: with PYTHONDONTWRITEBYTECODE every start compiles the project")
    args = parser.parse_args(argv)
    python = [sys.executable]
    work = Path(tempfile.mkdtemp(prefix="bench-startup-"))
    env = child_environment(work, from_source=args.from_source)
    variants = {"this checkout": env}
    if args.baseline is not None:
        variants["baseline"] = {**env, "PYTHONPATH": str(args.baseline.resolve())}
    try:
        capture = make_capture(work, args.size, env, with_truth=args.with_truth)
        samples: dict[str, list[tuple[float, float, float]]] = {"python -c pass": []}
        steps: dict[str, dict[str, list[float]]] = {variant: {} for variant in variants}
        # One run more than asked: the first of every command warms the bytecode cache and is dropped.
        for repeat in range(args.repeats + 1):
            bare = timed_process(python + ["-c", "pass"], env, work)[:3]
            samples["python -c pass"].append(bare)
            for name, arguments in HELP_COMMANDS.items():
                help_of = timed_process(python + ["-m", "appliance", *arguments], env, work)[:3]
                samples.setdefault(name, []).append(help_of)
            for variant, variant_env in variants.items():
                suffix = "" if variant == "this checkout" else f" ({variant})"
                help_run = timed_process(python + ["-m", "appliance", "reconstruct", "--help"], variant_env, work)[:3]
                if suffix:
                    samples.setdefault(f"reconstruct --help{suffix}", []).append(help_run)
                out_folder = work / f"result{repeat}"
                wall, cpu, peak, out = timed_process(
                    python + ["-m", "appliance", "reconstruct", str(capture), "--out", str(out_folder)],
                    variant_env, work)
                samples.setdefault(f"reconstruct {args.size} MP{suffix}", []).append((wall, cpu, peak))
                for step, seconds in reconstruct_steps(wall, bare[0], help_run[0] - bare[0],
                                                       json.loads(out)).items():
                    steps[variant].setdefault(step, []).append(seconds)
                shutil.rmtree(out_folder)
        samples = {name: runs[1:] for name, runs in samples.items()}
        steps = {variant: {step: runs[1:] for step, runs in by_step.items()} for variant, by_step in steps.items()}
    finally:
        shutil.rmtree(work, ignore_errors=True)

    bare_s = statistics.median(s for s, _, _ in samples["python -c pass"])
    bare_cpu = statistics.median(c for _, c, _ in samples["python -c pass"])
    print(f"\nWhole processes, medians of {args.repeats} interleaved runs (seconds; 'over python' is "
          f"the median minus that of 'python -c pass'; CPU is user + system, steadier on a busy machine)")
    header = (f"{'command':<34}{'median s':>10}{'over python s':>15}{'ratio':>8}"
              f"{'CPU s':>8}{'CPU over python':>17}{'peak MB':>9}")
    print(header)
    print("-" * len(header))
    for name, runs in samples.items():
        median_s = statistics.median(s for s, _, _ in runs)
        cpu_s = statistics.median(c for _, c, _ in runs)
        peak_mb = statistics.median(m for _, _, m in runs)
        print(f"{name:<34}{median_s:>10.3f}{median_s - bare_s:>15.3f}{median_s / bare_s:>8.1f}"
              f"{cpu_s:>8.3f}{cpu_s - bare_cpu:>17.3f}{peak_mb:>9.0f}")

    print(f"\nreconstruct at {args.size} MP, its wall time step by step (median seconds, and the share of "
          f"python -c pass's {bare_s:.3f} s; each step's median, so they need not add up exactly)")
    header = f"{'step':<62}" + "".join(f"{variant:>16}{'x python':>10}" for variant in variants)
    print(header)
    print("-" * len(header))
    names = {**STEP_NAMES, **{name: name for name in steps["this checkout"] if name not in STEP_NAMES}}
    for step, label in names.items():
        cells = ""
        for variant in variants:
            runs = steps[variant].get(step)
            cells += (f"{statistics.median(runs):>16.3f}{statistics.median(runs) / bare_s:>10.1f}" if runs
                      else f"{'-':>16}{'':>10}")
        print(f"{label:<62}{cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
