"""Prometheus text exposition (format 0.0.4), small enough not to need a client library.

Counters and histograms are fed by the service; gauges are read from callbacks when
``/metrics`` is scraped, so they are never stale.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable

LabelValues = tuple[str, ...]
STAGE_BUCKETS_S = (0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _labels(names: Iterable[str], values: Iterable[str]) -> str:
    pairs = [f'{n}="{_escape(str(v))}"' for n, v in zip(names, values)]
    return "{" + ",".join(pairs) + "}" if pairs else ""


class Counter:
    def __init__(self, name: str, help_text: str, label_names: tuple[str, ...] = ()) -> None:
        self.name, self.help, self.label_names = name, help_text, label_names
        self._values: dict[LabelValues, float] = {}
        self._lock = threading.Lock()

    def inc(self, *label_values: str, amount: float = 1.0) -> None:
        with self._lock:
            self._values[label_values] = self._values.get(label_values, 0.0) + amount

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} counter"]
        with self._lock:
            for values, total in sorted(self._values.items()):
                lines.append(f"{self.name}{_labels(self.label_names, values)} {total:g}")
        return lines


class Histogram:
    def __init__(self, name: str, help_text: str, label_names: tuple[str, ...] = (),
                 buckets: tuple[float, ...] = STAGE_BUCKETS_S) -> None:
        self.name, self.help, self.label_names, self.buckets = name, help_text, label_names, buckets
        self._series: dict[LabelValues, list[float]] = {}  # bucket counts, then sum and count
        self._lock = threading.Lock()

    def observe(self, value: float, *label_values: str) -> None:
        with self._lock:
            series = self._series.setdefault(label_values, [0.0] * (len(self.buckets) + 2))
            for index, bound in enumerate(self.buckets):
                if value <= bound:
                    series[index] += 1
            series[-2] += value
            series[-1] += 1

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} histogram"]
        with self._lock:
            for values, series in sorted(self._series.items()):
                names = (*self.label_names, "le")
                for bound, count in zip((*self.buckets, math.inf), (*series[:-2], series[-1])):
                    le = "+Inf" if math.isinf(bound) else f"{bound:g}"
                    lines.append(f"{self.name}_bucket{_labels(names, (*values, le))} {count:g}")
                lines.append(f"{self.name}_sum{_labels(self.label_names, values)} {series[-2]:g}")
                lines.append(f"{self.name}_count{_labels(self.label_names, values)} {series[-1]:g}")
        return lines


GaugeReader = Callable[[], dict[LabelValues, float]]


class Gauge:
    def __init__(self, name: str, help_text: str, label_names: tuple[str, ...], read: GaugeReader) -> None:
        self.name, self.help, self.label_names, self.read = name, help_text, label_names, read

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} gauge"]
        for values, value in sorted(self.read().items()):
            lines.append(f"{self.name}{_labels(self.label_names, values)} {value:g}")
        return lines


class Registry:
    def __init__(self) -> None:
        self.metrics: list[Counter | Histogram | Gauge] = []

    def add(self, metric):
        self.metrics.append(metric)
        return metric

    def render(self) -> str:
        return "\n".join(line for metric in self.metrics for line in metric.render()) + "\n"


def numeric_items(status: dict[str, object], prefix: str = "") -> dict[LabelValues, float]:
    """The numeric leaves of a (nested) status dict, e.g. a controller's error counters,
    keyed by their dotted path (``counters.crc_drops``)."""
    items: dict[LabelValues, float] = {}
    for key, value in status.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            items.update(numeric_items(value, prefix=f"{name}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            items[(name,)] = float(value)
    return items
