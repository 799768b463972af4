"""
A lean loop for a node's high-rate subscriptions and its timers.

rclpy's SingleThreadedExecutor rebuilds a wait set of every entity of a node (timers,
parameter services, QoS event handlers, …) for each message; for a controller that is
~0.35 ms of CPU per message here, against ~0.12 ms when one fixed wait set holds only the
subscriptions that carry a message every control step (measured with an echo between two
processes). :func:`spin_hot` waits on a wait set of those subscriptions and of the node's
timers; it takes the oldest queued message of each ready subscription (every queued one
with ``batch``) and passes it to the subscription's own callback, then calls the timers
that are due, and gives the executor a non-blocking turn for everything else (services,
the other subscriptions: every callback ready then, :func:`executor_turn`) every
``period`` seconds. Everything runs in this thread, one callback at a time; a message the
executor happens to take goes to the same callback, so order is kept.

The wait set and handle calls are rclpy's internal API (``rclpy.impl``), the one the
executors themselves use: the same calls, in the same way, as Executor._take_timer and
Executor._take_subscription.
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

from rclpy.executors import (ConditionReachedException, Executor, ShutdownException,
                             TimeoutException)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.timer import Timer


def take_one(subscription: Subscription) -> int:
    """Pass the oldest queued message of ``subscription`` to its callback; return 0 or 1."""
    handle = subscription.handle
    with handle:
        taken = handle.take_message(subscription.msg_type, subscription.raw)
    if taken is None:
        return 0
    subscription.callback(taken[0])
    return 1


def take_all(subscription: Subscription) -> int:
    """Pass every queued message of ``subscription`` to its callback; return how many."""
    count = 0
    while take_one(subscription):
        count += 1
    return count


def executor_turn(executor: Executor) -> int:
    """
    Run the callbacks of one non-blocking wait of the executor; return how many.

    ``Executor.spin_once`` runs one callback: a turn every ``period`` seconds would serve
    a message of a non-hot subscription (a new plan in flight) only after every message
    queued before it elsewhere (a listener, /clock), one per period. One wait's callbacks,
    all of them, and no more: a loop until nothing is ready would follow the per-step
    traffic that the lean wait set serves, with a wait on every entity of every node per
    message (one turn of one wait took up to 11 ms in a process hosting sixteen
    controllers). ``_wait_for_ready_callbacks`` is the generator behind ``spin_once``:
    one wait, then every ready callback (rclpy's internal API, as above).
    """
    done = 0
    try:
        for handler, _, _ in executor._wait_for_ready_callbacks(timeout_sec=0.0):
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            done += 1
    except (TimeoutException, ShutdownException, ConditionReachedException):
        pass
    return done


def call_if_due(timer: Timer) -> None:
    """Call ``timer``'s callback if its period has elapsed (as the executor does)."""
    with timer.handle:
        if not timer.handle.is_timer_ready():
            return
        timer.handle.call_timer()
    timer.callback()


def spin_hot(executor: Executor, node: Node, hot: Callable[[], list[Subscription]],
             period: float = 0.5, should_stop: Callable[[], bool] = lambda: False,
             nodes: Callable[[], list[Node]] | None = None, batch: float = 0.0,
             after_messages: Callable[[], None] | None = None) -> None:
    """
    Spin ``node`` until its context shuts down or ``should_stop()``; see the module doc.

    ``hot()`` returns the high-rate subscriptions (it may change between calls). The timers
    served are those of ``nodes()`` (default: ``node`` alone): a process that hosts several
    nodes (:mod:`team_control.ros.controller_group`) serves them all in one wait set.
    ``batch`` > 0: after a turn, sleep until ``batch`` seconds have passed since it began,
    so that messages gather and one wake-up takes many (a node that needs no low latency:
    the recorder). ``after_messages()`` is called after the messages of each turn, before
    its timers, and after an executor turn that ran a callback (the composed controllers
    publish the commands of the turn then).
    """
    context = node.context
    last_turn = 0.0
    timeout_ns = int(period * 1e9)
    wait_set: Any = None    # an _rclpy.WaitSet (the C extension has no type stubs)
    size: tuple[int, int] | None = None
    hosted = nodes if nodes is not None else (lambda: [node])
    take = take_all if batch > 0.0 else take_one
    while context.ok() and not should_stop():
        began = time.monotonic()
        subscriptions = hot()
        timers = [timer for member in hosted() for timer in member.timers
                  if not timer.is_canceled()]
        if not subscriptions and not timers:
            executor.spin_once(timeout_sec=period)
            continue
        if size != (len(subscriptions), len(timers)):
            size = (len(subscriptions), len(timers))
            wait_set = _rclpy.WaitSet(size[0], 0, size[1], 0, 0, 0, context.handle)
        # the handles are held while the wait set refers to them (as the executors do);
        # entered and left directly: an ExitStack costs ~1 µs per entity, and a process
        # hosting sixteen controllers has ~100 of them
        entities: list[Subscription | Timer] = [*subscriptions, *timers]
        held = [entity.handle for entity in entities]
        held.append(context.handle)
        for handle in held:
            handle.__enter__()
        try:
            wait_set.clear_entities()
            for subscription in subscriptions:
                wait_set.add_subscription(subscription.handle)
            for timer in timers:
                wait_set.add_timer(timer.handle)
            wait_set.wait(timeout_ns)
        finally:
            for handle in reversed(held):
                handle.__exit__(None, None, None)
        ready_timers = wait_set.get_ready_entities('timer')
        ready = wait_set.get_ready_entities('subscription')
        # messages first: a pose waiting behind the timers that came due with it (a process
        # hosting ten controllers has forty tick timers) would wait for all of them; one
        # message per ready subscription and turn (a subscription with more stays ready: the
        # next wait returns at once), all of them when batching (take)
        for subscription in subscriptions:
            # a callback may have ended the node (finish())
            if subscription.handle.pointer in ready and context.ok():
                take(subscription)
        if after_messages is not None:
            after_messages()
        for timer in timers:
            if timer.handle.pointer in ready_timers and context.ok():
                call_if_due(timer)
        if not context.ok():
            break
        now = time.monotonic()
        if now - last_turn >= period:
            last_turn = now
            # the executor may take hot messages too (its wait set holds every entity)
            if executor_turn(executor) and after_messages is not None:
                after_messages()
        if batch > 0.0:
            rest = batch - (time.monotonic() - began)
            if rest > 0.0:
                time.sleep(rest)
