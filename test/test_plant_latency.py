"""Latency bookkeeping of the plant in realtime mode."""
from hammer_plant.latency import LatencyMonitor


def test_latency_and_misses_counted():
    mon = LatencyMonitor(period_s=0.004)
    mon.sample_published(0.000)
    mon.command_received(0.0005)   # 0.5 ms, in time
    mon.command_received(0.0007)   # nothing pending: not a latency
    mon.sample_published(0.004)    # never answered ...
    mon.sample_published(0.0085)   # ... and 4.5 ms old now: a miss
    mon.command_received(0.0100)   # 1.5 ms for the sample at 8.5 ms
    mon.sample_published(0.012)
    mon.command_received(0.0170)   # 5 ms: answered, but after its deadline
    s = mon.summary()
    assert s.samples == 4 and s.deadline_misses == 2
    assert abs(s.latency_max_ms - 5.0) < 1e-9
    assert abs(s.latency_p50_ms - 1.5) < 1e-9


def test_catch_up_sample_is_not_a_miss():
    """A timer catching up publishes two samples within a period; both answered in time."""
    mon = LatencyMonitor(period_s=0.004)
    mon.sample_published(0.000)
    mon.sample_published(0.0005)
    mon.command_received(0.0010)
    mon.command_received(0.0015)
    s = mon.summary()
    assert s.deadline_misses == 0 and abs(s.latency_max_ms - 1.0) < 1e-9


def test_empty_summary_is_nan_not_zero():
    s = LatencyMonitor(period_s=0.004).summary()
    assert s.samples == 0 and s.latency_p99_ms != s.latency_p99_ms


def test_realtime_plant_writes_latency_report(ros_context, executor, tmp_path):
    import json

    from conftest import spin_until
    from test_plant_node import Responder, make_plant

    report = tmp_path / "latency.json"
    plant = make_plant(ros_context, mode="realtime", sample_rate_hz=250.0,
                       latency_report_file=str(report))
    responder = Responder(ros_context, lambda frame: -5.0)
    executor.add_node(plant)
    executor.add_node(responder)
    assert spin_until(executor, lambda: len(responder.frames) >= 50, 20.0)
    plant.close()
    data = json.loads(report.read_text())
    assert data["samples"] >= 50
    assert 0.0 < data["latency_p50_ms"] <= data["latency_p99_ms"] <= data["latency_max_ms"]


def test_a_sample_the_link_knows_unanswered_is_a_miss_at_once():
    """On the I/O link a command names the sample it answers: a sample whose window ended
    without its answer is a miss then, and the next answer is matched to the next sample."""
    mon = LatencyMonitor(period_s=0.004)
    mon.sample_published(0.000)
    mon.unanswered()
    mon.sample_published(0.0035)   # under a period after the first: it would still be pending
    mon.command_received(0.0040)
    mon.unanswered()               # nothing pending: nothing counted
    s = mon.summary()
    assert s.samples == 2 and s.deadline_misses == 1
    assert abs(s.latency_max_ms - 0.5) < 1e-9
