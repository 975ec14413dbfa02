"""The pipeline's thread pool: pieces in order, on several threads, never nested, and the
reconstruction bit for bit the same on one thread as on several."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline import fft, lambertian, parallel
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct
from appliance.reconstruction.inputs import rig_lights
from tests.conftest import SMALL_RIG


def test_results_come_in_the_items_order_on_one_thread_and_on_several():
    items = list(range(50))
    for count in (1, 3):
        with parallel.threads(count):
            assert parallel.map_pieces(lambda item: item * item, items) == [item * item for item in items]


def test_one_thread_runs_every_piece_on_the_caller():
    with parallel.threads(1):
        seen = set(parallel.map_pieces(lambda _: threading.get_ident(), range(8)))
    assert seen == {threading.get_ident()}


def test_pieces_run_at_once_on_several_threads():
    both = threading.Barrier(2, timeout=10)  # breaks (and fails the test) unless two pieces meet

    def meet(_):
        both.wait()
        return threading.get_ident()

    with parallel.threads(2):
        assert len(set(parallel.map_pieces(meet, range(2)))) == 2


def test_a_piece_asking_for_parallel_work_gets_it_on_its_own_thread():
    def inner(_):
        return parallel.thread_count(), set(parallel.map_pieces(lambda _: threading.get_ident(), range(4)))

    with parallel.threads(2):
        for count, threads in parallel.map_pieces(inner, range(4)):
            assert count == 1 and len(threads) == 1


def test_an_exception_in_a_piece_is_raised_to_the_caller():
    def fail_on_three(item):
        if item == 3:
            raise ValueError("piece 3")
        return item

    with parallel.threads(2), pytest.raises(ValueError, match="piece 3"):
        parallel.map_pieces(fail_on_three, range(10))


def test_thread_counts():
    with parallel.threads(0):
        assert parallel.thread_count() == parallel.available_cores() >= 1
    with parallel.threads(5):
        assert parallel.thread_count() == 5
    with pytest.raises(ValueError, match="thread count"):
        with parallel.threads(-1):
            pass


def test_spans_cover_the_range_once():
    with parallel.threads(3):
        parts = parallel.spans(1000, least=100)
        assert len(parts) == 3
        assert np.array_equal(np.concatenate([np.arange(1000)[part] for part in parts]), np.arange(1000))
        assert parallel.spans(150, least=100) == [slice(0, 150)]


@pytest.mark.parametrize("light_model", ["distant", "near"])
def test_the_reconstruction_is_the_same_bit_for_bit_on_one_thread_and_on_two(light_model, monkeypatch):
    config = AppConfig(**{**SMALL_RIG, "rig": {**SMALL_RIG["rig"], "light_model": light_model}})
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    lights = rig_lights(config, list(range(1, len(world.leds) + 1)))
    # Many pieces of every kind, on a small image: blocks, spans and bands of rows.
    monkeypatch.setattr(lambertian, "BLOCK_PIXELS", 3000)
    monkeypatch.setattr(parallel, "LEAST_SPAN", 5000)

    def run(threads: int):
        return reconstruct(frames, lights, bit_depth=world.bit_depth, ambient=ambient,
                           pixel_pitch_mm=config.rig.pixel_pitch_mm, settings=ReconstructionSettings(threads=threads))

    one, two = run(1), run(2)
    for field in dataclasses.fields(one):
        if field.name == "timings_s":
            continue
        first, second = getattr(one, field.name), getattr(two, field.name)
        if isinstance(first, np.ndarray):
            assert np.array_equal(first, second, equal_nan=first.dtype.kind == "f"), field.name
        else:
            assert first == second, field.name


@pytest.mark.parametrize("threads", [1, 3])
def test_the_transforms_use_the_reconstructions_threads(threads, monkeypatch):
    """``pipeline.threads`` bounds the FFTs too: an integrator who keeps a core for the
    camera and the web server (threads: 1) gets no transform on a second one."""
    config = AppConfig(**SMALL_RIG)
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    workers_asked = []
    for name in ("dctn", "idctn", "rfft2", "irfft2"):
        transform = getattr(fft, name)
        monkeypatch.setattr(fft, name, lambda *args, _transform=transform, **kwargs: (
            workers_asked.append(kwargs.get("workers")), _transform(*args, **kwargs))[1])
    reconstruct(frames, rig_lights(config, list(range(1, len(world.leds) + 1))), bit_depth=world.bit_depth,
                ambient=ambient, pixel_pitch_mm=config.rig.pixel_pitch_mm,
                settings=ReconstructionSettings(threads=threads))
    # A transform inside a piece of pooled work (a large mask's coarse start) takes one.
    assert workers_asked and max(workers_asked) == threads and set(workers_asked) <= {1, threads}
