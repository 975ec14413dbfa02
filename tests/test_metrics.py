"""The Prometheus text exposition written by hand."""

from appliance.service.metrics import Counter, Gauge, Histogram, Registry, numeric_items


def test_controller_counters_become_metrics():
    status = {"link": "up", "counters": {"retries": 3, "crc_drops": 1}, "ok": True, "lit": [0.0]}
    assert numeric_items(status) == {("counters.retries",): 3.0, ("counters.crc_drops",): 1.0}
    text = "\n".join(Gauge("c", "help", ("name",), lambda: numeric_items(status)).render())
    assert 'c{name="counters.retries"} 3' in text


def test_histogram_buckets_are_cumulative_and_labels_escaped():
    registry = Registry()
    histogram = registry.add(Histogram("t_seconds", "time", ("stage",), buckets=(0.1, 1.0)))
    counter = registry.add(Counter("n_total", "count", ("outcome",)))
    for value in (0.05, 0.5, 5.0):
        histogram.observe(value, "cap")
    counter.inc('we"ird\n')
    text = registry.render()
    assert 't_seconds_bucket{stage="cap",le="0.1"} 1' in text
    assert 't_seconds_bucket{stage="cap",le="1"} 2' in text
    assert 't_seconds_bucket{stage="cap",le="+Inf"} 3' in text
    assert 't_seconds_count{stage="cap"} 3' in text and 't_seconds_sum{stage="cap"} 5.55' in text
    assert 'n_total{outcome="we\\"ird\\n"} 1' in text
    assert text.endswith("\n")
