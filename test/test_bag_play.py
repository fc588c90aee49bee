"""The player node in-process (and the play executable once): order, values, /clock,
topic selection, remapping, start offset, loop, pause/step services, rate parameter."""
from __future__ import annotations

import subprocess

import pytest
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from bag_helpers import (exe, msg_class, plain, qos_of, sample_messages, sub_env, type_of,
                         write_bag)
from conftest import call_trigger, spin_until
from hammer_msgs_py.names import Services, Topics
from hammer_sensors.bag.player_node import BagPlayer
from hammer_sensors.bag.recorder_node import BagRecorder
from hammer_sensors.bag.selection import TopicSelection

QUIET = [rclpy.parameter.Parameter("diagnostics_period_s", value=60.0)]
A, B = Topics.VALVE_COMMAND, "/hammer/test/b"
PERIOD_NS, T0 = 4_000_000, 1_000_000_000


class Listener:
    """Subscribes to topics (and /clock) and keeps what arrives, in order."""

    def __init__(self, context, executor, topics, clock=True, types=None, **node_kwargs):
        self.node = Node("bag_test_listener", context=context, **node_kwargs)
        executor.add_node(self.node)
        self.got: list[tuple[str, object]] = []
        self.clocks: list[int] = []
        types = types or {}
        self.subs = [self.node.create_subscription(
            types.get(t, Float64), t, lambda m, t=t: self.got.append((t, m)),
            100) for t in topics]
        if clock:
            self.node.create_subscription(
                Clock, Topics.CLOCK,
                lambda m: self.clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))

    def values(self, topic=None):
        return [m.data for t, m in self.got if topic is None or t == topic]


def make_player(context, executor, bag, **kwargs):
    player = BagPlayer(bag, context=context, parameter_overrides=QUIET, **kwargs)
    executor.add_node(player)
    return player


def wait_publishers_matched(executor, player, n=1):
    pubs = list(player._publishers_by_topic.values())
    assert spin_until(executor, lambda: all(p.get_subscription_count() >= n for p in pubs), 10.0)
    if player._clock_pub is not None:
        assert spin_until(executor, lambda: player._clock_pub.get_subscription_count() >= n, 10.0)


def test_replay_in_order_with_clock(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=20, topics=[A, B])
    listener = Listener(ros_context, executor, [A, B])
    player = make_player(ros_context, executor, bag, rate=10.0, clock_topics=[A],
                         start_paused=True)
    wait_publishers_matched(executor, player)
    player.resume()
    assert spin_until(executor, lambda: len(listener.got) == 40, 10.0), len(listener.got)
    assert spin_until(executor, player.done.is_set, 5.0)
    # Per topic, in bag order (the receiving executor may interleave topics its own way).
    assert listener.values(A) == listener.values(B) == [float(k) for k in range(20)]
    stamps = [T0 + k * PERIOD_NS for k in range(20)]
    assert spin_until(executor, lambda: listener.clocks[-1:] == stamps[-1:], 2.0)
    assert set(listener.clocks) <= set(stamps) and listener.clocks == sorted(listener.clocks)
    assert len(listener.clocks) >= 18  # best effort: one before every message of A, barely a loss
    assert player.counts == {A: 20, B: 20}


def test_sim_time_node_follows_the_bag_clock(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=10)
    follower = Listener(ros_context, executor, [A], clock=False,
                        parameter_overrides=[rclpy.parameter.Parameter("use_sim_time", value=True)])
    player = make_player(ros_context, executor, bag, rate=10.0, clock_hz=200.0, start_paused=True)
    wait_publishers_matched(executor, player, n=1)
    player.resume()
    assert spin_until(executor, lambda: len(follower.got) == 10, 10.0)
    last = T0 + 9 * PERIOD_NS
    assert spin_until(executor, lambda: follower.node.get_clock().now().nanoseconds >= T0, 5.0)
    assert T0 <= follower.node.get_clock().now().nanoseconds <= last


def test_topics_remap_and_start_offset(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=20, topics=[A, B])
    listener = Listener(ros_context, executor, ["/replayed", A, B], clock=False)
    player = make_player(ros_context, executor, bag, rate=20.0, topics=[A],
                         remap={A: "/replayed"}, start_offset_s=0.02, start_paused=True)
    wait_publishers_matched(executor, player)
    player.resume()
    assert spin_until(executor, player.done.is_set, 10.0)
    assert spin_until(executor, lambda: len(listener.got) == 15, 5.0), listener.got
    assert listener.values("/replayed") == [float(k) for k in range(5, 20)]
    assert listener.values(A) == [] and listener.values(B) == []


def test_loop_plays_again(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=5)
    listener = Listener(ros_context, executor, [A], clock=False)
    player = make_player(ros_context, executor, bag, rate=20.0, loop=True, start_paused=True)
    wait_publishers_matched(executor, player)
    player.resume()
    assert spin_until(executor, lambda: len(listener.got) >= 12, 10.0)
    player.close()
    assert listener.values()[:12] == [0.0, 1.0, 2.0, 3.0, 4.0] * 2 + [0.0, 1.0]
    assert player.loops >= 2


def test_pause_step_resume_services(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=6, period_ns=10**9)  # 1 s apart: only steps move it
    listener = Listener(ros_context, executor, [A], clock=False)
    player = make_player(ros_context, executor, bag, start_paused=True)
    wait_publishers_matched(executor, player)
    for k in range(3):
        assert call_trigger(executor, listener.node, Services.PLAYER_STEP).success
        assert spin_until(executor, lambda: len(listener.got) == k + 1, 5.0)
    assert listener.values() == [0.0, 1.0, 2.0]
    assert player.paused
    player.set_rate(1000.0)
    assert call_trigger(executor, listener.node, Services.PLAYER_RESUME).success
    assert not call_trigger(executor, listener.node, Services.PLAYER_STEP).success  # not paused
    assert spin_until(executor, player.done.is_set, 10.0)
    assert spin_until(executor, lambda: len(listener.got) == 6, 5.0)
    assert listener.values() == [float(k) for k in range(6)]
    assert player.report.counters["refused_requests"] == 1


def test_pause_service_stops_playback(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=6, period_ns=10**9)
    listener = Listener(ros_context, executor, [A], clock=False)
    player = make_player(ros_context, executor, bag, start_paused=True)
    wait_publishers_matched(executor, player)
    player.step()
    assert spin_until(executor, lambda: len(listener.got) == 1, 5.0)
    assert call_trigger(executor, listener.node, Services.PLAYER_RESUME).success
    assert call_trigger(executor, listener.node, Services.PLAYER_PAUSE).success
    assert player.paused
    from hammer_msgs_py.names_bag import BagServices
    assert call_trigger(executor, listener.node, BagServices.PLAYER_IS_PAUSED).success
    assert call_trigger(executor, listener.node, BagServices.PLAYER_TOGGLE).success
    assert not player.paused


def test_rate_parameter_is_validated_and_applied(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=3)
    player = make_player(ros_context, executor, bag, start_paused=True, rate=2.5)
    assert player.get_parameter("rate").value == 2.5 and player.clock.rate == 2.5
    result = player.set_parameters([rclpy.parameter.Parameter("rate", value=4.0)])[0]
    assert result.successful and player.clock.rate == 4.0
    result = player.set_parameters([rclpy.parameter.Parameter("rate", value=-1.0)])[0]
    assert not result.successful and "below minimum" in result.reason
    assert player.clock.rate == 4.0


def test_record_then_replay_every_cell_type(ros_context, executor, tmp_path):
    topics = [Topics.ADC, Topics.VALVE_COMMAND, Topics.STATE, Topics.JOY, Topics.REFERENCE,
              Topics.DIAGNOSTICS]
    pub_node = Node("bag_test_source", context=ros_context)
    executor.add_node(pub_node)
    pubs = {t: pub_node.create_publisher(msg_class(type_of(t)), t, qos_of(t)) for t in topics}
    rec = BagRecorder(tmp_path / "bag", TopicSelection(topics=tuple(topics)), context=ros_context,
                      parameter_overrides=QUIET)
    executor.add_node(rec)
    assert spin_until(executor, lambda: set(topics) <= set(rec.recorded_topics), 10.0)
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()), 10.0)
    sent = []
    for k in range(3):
        for topic, msg in sample_messages(k).items():
            if topic in pubs:
                before = rec.counts()[topic]
                pubs[topic].publish(msg)
                assert spin_until(executor, lambda: rec.counts()[topic] == before + 1, 5.0)
                sent.append((topic, plain(msg)))
    rec.close()
    executor.remove_node(rec)
    rec.destroy_node()

    replayed = [t.replace("/hammer/", "/replay/") if t.startswith("/hammer/") else "/replay" + t
                for t in topics]
    listener = Listener(ros_context, executor, replayed, clock=False,
                        types={r: msg_class(type_of(t)) for r, t in zip(replayed, topics)})
    player = make_player(ros_context, executor, tmp_path / "bag", rate=50.0, start_paused=True,
                         remap=dict(zip(topics, replayed)))
    wait_publishers_matched(executor, player)
    player.resume()
    assert spin_until(executor, lambda: len(listener.got) == len(sent), 10.0), len(listener.got)
    back = dict(zip(replayed, topics))
    for topic in topics:  # per topic, in order, field for field
        assert [plain(m) for t, m in listener.got if back[t] == topic] == \
            [m for t, m in sent if t == topic]


@pytest.mark.slow
def test_play_executable_end_to_end(ros_context, executor, tmp_path):
    bag = write_bag(tmp_path / "bag", n=25)
    listener = Listener(ros_context, executor, [A])
    proc = subprocess.Popen(exe("play") + [str(bag), "-r", "1", "--clock", "100", "-p",
                                           "--ros-args", "-r", "__node:=bag_test_player"],
                            env=sub_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = listener.node.create_client(Trigger, Services.PLAYER_RESUME)
        assert spin_until(executor, lambda: proc.poll() is not None or (
            client.service_is_ready() and listener.node.count_publishers(A) >= 1
            and listener.node.count_publishers(Topics.CLOCK) >= 1), 30.0)
        assert proc.poll() is None, proc.communicate()
        future = client.call_async(Trigger.Request())
        assert spin_until(executor, future.done, 10.0) and future.result().success
        assert spin_until(executor, lambda: proc.poll() is not None or len(listener.got) == 25, 30.0)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert listener.values() == [float(k) for k in range(25)]
    assert "played 25 messages" in err
    assert listener.clocks and listener.clocks == sorted(listener.clocks)
