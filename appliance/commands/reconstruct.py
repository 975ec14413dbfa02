"""``appliance reconstruct DIR --out OUT``: a capture or DiLiGenT folder into a results folder.

A person waits for this at the kiosk, so the work that does not hold the GIL runs beside
the work that does: NFIQ 2's model is built from the start (before numpy, OpenCV and
pydantic load), the frames are decoded while the pipeline's modules are imported, and the
print is scored while the results are written (their PNGs on threads of their own).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from appliance.commands.options import parse_led_list, progress_printer, read_capture_argument
from appliance.interchange import nbis_engine
from appliance.permanent import exit_at_once, is_own_process, permanent
from appliance.storage.atomic import atomic_folder, sync_files


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, help="capture folder (capture.json) or DiLiGenT-layout folder")
    parser.add_argument("--out", required=True, type=Path, help="results folder to create (must not exist)")
    parser.add_argument("--pitch-mm", type=float, help="pixel pitch in mm (overrides capture.json)")
    parser.add_argument("--leds", type=parse_led_list, help="use only these LEDs, e.g. 1,3,5,7")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace, config_loader) -> int:
    blas_on_one_thread()
    nbis_engine.prepare_nfiq2()
    progress = progress_printer("reconstruct")
    # The command's steps (seconds of this thread's wall clock; ``pipeline`` holds the
    # stages of ``timings_s``): with the start-up before ``run`` they make the process's time.
    steps_s: dict[str, float] = {}
    clock = time.perf_counter()
    with permanent():
        config = config_loader()
    steps_s["config"] = time.perf_counter() - clock
    # The same steps' own durations on the worker thread, overlapped with the main thread's.
    background_s: dict[str, float] = {}
    progress(f"reading {args.folder}")
    with ThreadPoolExecutor(max_workers=1) as worker:
        clock = time.perf_counter()
        reading = worker.submit(timed, background_s, "read", read_capture_argument, args,
                                max_leds=config.pipeline.max_leds)
        # Imported here, not at the top, so that they load while the frames are decoded
        # (and so that ``reconstruct --help`` needs neither scipy nor the pipeline).
        with permanent():
            from appliance.reconstruction.assess import assess
            from appliance.reconstruction.inputs import reconstruction_settings
            from appliance.reconstruction.run import run_pipeline, write_result_folder

        steps_s["import"] = time.perf_counter() - clock
        data = timed(steps_s, "read", reading.result)
        settings = reconstruction_settings(config.pipeline)
        frames = data.frames.shape
        progress(f"reconstructing {frames[0]} frames of {frames[2]}x{frames[1]}")
        result = timed(steps_s, "pipeline", run_pipeline, data, settings)
        progress(f"assessing the print and writing results into {args.out}")
        clock = time.perf_counter()
        assessing = worker.submit(timed, background_s, "quality", assess, result, data, config.quality)
        with atomic_folder(args.out) as folder:
            def quality() -> dict:
                sync_files(folder)  # the files' data reach the disk while NFIQ 2 scores the print
                return timed(steps_s, "quality", assessing.result)

            write_result_folder(folder, data, result, settings, quality=quality)
        steps_s["write"] = time.perf_counter() - clock - steps_s["quality"]
    report = {"out": str(args.out), "timings_s": result.timings_s, "command_s": steps_s,
              "background_s": background_s, **result.figures, "quality": assessing.result()}
    print(json.dumps(report, indent=2))
    exit_at_once(0)  # every file is written and synced: nothing is left for the teardown to do
    return 0


def blas_on_one_thread() -> None:
    """OpenBLAS without worker threads in the command's own process, unless its environment
    says otherwise; called before numpy loads.

    numpy, OpenCV and scipy each bring an OpenBLAS that starts a worker per further core as it
    loads, and the workers spin a while before they sleep: 0.1 s of CPU taken from the frames'
    decoding and NFIQ 2's model on a 2-core board. The pipeline runs BLAS on one thread anyway (its calls
    are tiny; ``threadpool_limits`` in ``pipeline.reconstruct``), and nothing else here
    calls BLAS on arrays big enough for threads.
    """
    if is_own_process():
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def timed(seconds: dict[str, float], step: str, function, *args, **kwargs):
    """``function(*args, **kwargs)``, its wall-clock duration stored as ``seconds[step]``."""
    clock = time.perf_counter()
    try:
        return function(*args, **kwargs)
    finally:
        seconds[step] = time.perf_counter() - clock
