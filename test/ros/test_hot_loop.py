"""
The lean loop (team_control.ros.hot_loop) in one process: what the executor's turn serves.

The lean wait set holds a node's per-step subscriptions; everything else waits for the
executor's turn every ``period``. These tests use a private context and plain topics.
"""

from __future__ import annotations

import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header
from team_control.ros import topics
from team_control.ros.hot_loop import executor_turn, spin_hot, take_all, take_one


def matched(subscriptions, timeout: float = 10.0) -> None:
    """Wait until every subscription in ``subscriptions`` has matched its publisher."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not all(
            sub.handle.get_publisher_count() for sub in subscriptions):
        time.sleep(0.01)


pytestmark = pytest.mark.ros

SETTLE = 1.0
"""Seconds given to the middleware to deliver a message within the process."""


def test_executor_turn_serves_every_ready_entity_at_once(context):
    """One turn runs the callbacks of every ready subscription (spin_once would run one)."""
    executor = SingleThreadedExecutor(context=context)
    node = Node('turn_check', context=context)
    executor.add_node(node)
    got: list[str] = []
    names = ('a', 'b', 'c')
    subs = [node.create_subscription(Header, f'/turn_check/{name}',
                                     lambda msg: got.append(msg.frame_id), topics.LATCHED)
            for name in names]
    pubs = [node.create_publisher(Header, f'/turn_check/{name}', topics.LATCHED)
            for name in names]
    matched(subs)
    for pub, name in zip(pubs, names):
        pub.publish(Header(frame_id=name))
    time.sleep(SETTLE)
    assert executor_turn(executor) == 3
    assert sorted(got) == list(names), got
    assert executor_turn(executor) == 0         # nothing left: one empty wait, no block
    executor.shutdown(timeout_sec=0.0)
    node.destroy_node()


def test_what_an_executor_turn_computes_leaves_in_that_turn(context):
    """
    A hot message the executor happens to take: ``after_messages`` runs right after it.

    The composed controllers hold their commands until ``after_messages``; before this was
    so, a pose taken by the executor's turn left its command waiting for the next wake-up of
    the lean wait set, which in lockstep never comes (halving a composed flight's speed).
    """
    executor = SingleThreadedExecutor(context=context)
    node = Node('flush_check', context=context)
    executor.add_node(node)
    held: list[float] = []
    sent: list[float] = []
    sub = node.create_subscription(Header, '/flush_check/in',
                                   lambda msg: held.append(time.monotonic()), topics.STATE)
    pub = node.create_publisher(Header, '/flush_check/in', topics.STATE)
    node.create_timer(30.0, lambda: None)     # a timer in the lean wait set, never due

    def after_messages() -> None:
        if len(held) > len(sent):
            sent.append(time.monotonic())

    matched([sub])
    pub.publish(Header(frame_id='pose'))
    time.sleep(SETTLE)
    period = 1.0
    started = time.monotonic()
    # the subscription is not in the lean wait set (hot: none): only the executor takes it
    spin_hot(executor, node, lambda: [], period=period, after_messages=after_messages,
             should_stop=lambda: bool(sent) or time.monotonic() > started + 5 * period)
    assert held and sent, (held, sent)
    assert sent[0] - held[0] < period / 2, sent[0] - held[0]
    executor.shutdown(timeout_sec=0.0)
    node.destroy_node()


def test_take_one_takes_the_oldest_take_all_every_queued_message(context):
    """take_one: the oldest queued message; take_all (the batching recorder): all, in order."""
    node = Node('take_check', context=context)
    got: list[str] = []
    sub = node.create_subscription(Header, '/take_check', lambda msg: got.append(msg.frame_id),
                                   topics.STATE)
    pub = node.create_publisher(Header, '/take_check', topics.STATE)
    matched([sub])
    for name in ('a', 'b', 'c', 'd'):
        pub.publish(Header(frame_id=name))
    time.sleep(SETTLE)
    assert take_one(sub) == 1 and got == ['a']
    assert take_all(sub) == 3 and got == ['a', 'b', 'c', 'd']
    assert take_one(sub) == 0 and take_all(sub) == 0
    node.destroy_node()


@pytest.mark.realtime
def test_composed_realtime_tick_timers_come_due_together(context, tmp_path):
    """
    Composed realtime controllers whose plans came at different times tick together.

    Once the loop has had a turn (ControllerGroup.align_ticks) one wake-up serves every
    node's tick timer, not one per node. Each node keeps its own timer; a node that takes a
    new plan (a new timer) is brought into phase again.
    """
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray
    from support.scenario_files import scenario_copy
    from team_control.numerics.plan import make_plan
    from team_control.ros.controller_group import ControllerGroup
    from team_control.ros.plan_codec import encode_gains
    from team_control.scenario_loader import load_scenario

    plan = make_plan(load_scenario(scenario_copy(tmp_path, 'paper_fig1.yaml', steps=50)))
    (tmp_path / 'other').mkdir()
    other = make_plan(load_scenario(scenario_copy(tmp_path / 'other', 'paper_fig1.yaml',
                                                  steps=50, safety={'filter': 'none'})))
    assert other.plan_id != plan.plan_id
    group = ControllerGroup(context=context, parameter_overrides=[
        Parameter('members', value=['uav1', 'uav2', 'uav3']),
        Parameter('lockstep', value=False), Parameter('pose_source', value='team')])

    def give_plans(nodes, plan=plan) -> None:
        for node in nodes:
            node.on_gains(deserialize_message(
                serialize_message(encode_gains(plan, plan.scenario.names.index(node.member))),
                Float64MultiArray))
            time.sleep(node.tick_timer.timer_period_ns / 3e9)    # a third of a tick apart

    def spread_ms() -> float:
        """Largest difference between two nodes' next ticks, modulo the tick (ms)."""
        timers = [node.tick_timer for node in group.controllers.values()]
        tick = timers[0].timer_period_ns
        due = sorted(timer.time_until_next_call() % tick for timer in timers)
        gaps = [b - a for a, b in zip(due, due[1:])] + [due[0] + tick - due[-1]]
        return (tick - max(gaps)) / 1e6

    nodes = list(group.controllers.values())
    # a third of a tick apart each: 2/3 of a tick; a loaded machine may sleep longer, and the
    # phases wrap: then again (each try new timers), so the check below is never vacuous
    for _ in range(5):
        give_plans(nodes)
        if spread_ms() > 1.0:
            break
    assert spread_ms() > 1.0
    group.hot_subscriptions()                   # what the lean loop calls at every turn
    assert spread_ms() < 0.2
    first = [node.tick_timer for node in nodes]
    # uav2: a new plan, a new timer, at a phase of its own (a chance of 0.4 ms in a 50 ms tick
    # that it falls in line by itself: then another plan, another timer)
    for plan_now in (other, plan, other, plan, other):
        give_plans(nodes[1:2], plan_now)
        if spread_ms() > 0.2:
            break
    assert nodes[1].tick_timer is not first[1] and spread_ms() > 0.2
    group.hot_subscriptions()
    assert spread_ms() < 0.2
    assert [node.tick_timer for node in nodes][::2] == first[::2]   # the others kept theirs
    group.destroy_node()
