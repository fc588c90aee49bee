"""Services whose requests wait, bounded, for their node to be ready, never blocking the executor.

An arm that comes a moment before the controller's first state, or a strike a sample before
the planner has seen the controller armed, waits for that moment (a couple of seconds at
most) instead of being refused; after the bound the service's callback answers as it would
have at once: refused, with the reason.  What a request waits for is a :class:`ReadyFuture`
from :meth:`ReadyWait.until`, completed by a short steady-clock timer once the condition
holds or the time is up.  Nothing sleeps: meanwhile the executor serves the node's other
callbacks (its states among them).

Why not an ``async def`` callback: rclpy's own executors can await one
(``Executor._execute_service`` through ``await_or_execute``), but they hold its callback
group for the whole wait (by default the node's one group: its state callbacks would wait
with it), and the EventsExecutor of the installed rclpy (7.1.6, Jazzy), which the cell runs,
sends the coroutine itself as the response (a TypeError: the client never hears back).  So
:meth:`ReadyWait.answer_when_ready` defers the answer itself, alike on every executor: the
executor hands the callback's result to ``Service.send_response`` with the request's header,
looked up on the service object; a waiting request's result is a marker there, and the
callback runs, and its answer goes out, when the wait is over.  A request with nothing to
wait for is answered at once by the same callback, exactly as before; a callback wrapped
before (hammer_msgs_py.audit_trail) stays wrapped.

Plain Python but for the lazy rclpy import (the timer's clock): the module loads without ROS.
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:  # annotations only: the module loads without ROS
    from rclpy.node import Node
    from rclpy.service import Service
    from rclpy.timer import Timer

# How often a waiting condition is looked at (steady time), only while something waits.
READY_POLL_PERIOD_S = 0.01


class ReadyFuture:
    """Completed once: True when the condition held in time, False when the time ran out."""

    def __init__(self) -> None:
        self.result: bool | None = None
        self._callbacks: list[Callable[[], None]] = []

    def done(self) -> bool:
        return self.result is not None

    def set_result(self, held: bool) -> None:
        self.result = bool(held)
        callbacks, self._callbacks = self._callbacks, []
        for callback in callbacks:
            callback()

    def add_done_callback(self, callback: Callable[[], None]) -> None:
        if self.done():
            callback()
        else:
            self._callbacks.append(callback)


class _Pending:
    """A request that waits: what for, and the callback that answers it afterwards."""

    def __init__(self, future: ReadyFuture, callback: Callable[[Any, Any], Any],
                 request: Any, response: Any) -> None:
        self.future, self.callback = future, callback
        self.request, self.response = request, response


def answer_now(result: Any) -> Any:
    """A service callback's result as its answer at once: a waiting request (what
    :meth:`ReadyWait.answer_when_ready` returns for one) answered as if its wait ran out now.
    For callers that run a callback directly, outside an executor (the fuzzer)."""
    if isinstance(result, _Pending):
        return result.callback(result.request, result.response)
    return result


class ReadyWait:
    """The conditions a node's requests wait for, each looked at every ``period_s`` of steady
    time by one timer that exists only while something waits.  ``waits`` counts the requests
    that had to wait, ``waits_timed_out`` those whose condition did not come in time."""

    def __init__(self, node: Node, period_s: float = READY_POLL_PERIOD_S) -> None:
        self._node = node
        self._period_s = float(period_s)
        self._waiting: list[tuple[Callable[[], bool], float, ReadyFuture]] = []
        self._timer: Timer | None = None
        self.waits = 0
        self.waits_timed_out = 0

    def until(self, condition: Callable[[], bool], timeout_s: float) -> ReadyFuture:
        """A future completed True once ``condition()`` holds (already done if it holds now),
        or False after ``timeout_s`` of steady time."""
        future = ReadyFuture()
        if condition():
            future.set_result(True)
            return future
        self.waits += 1
        self._waiting.append((condition, time.monotonic() + float(timeout_s), future))
        if self._timer is None:
            from rclpy.clock import Clock, ClockType  # lazy: ROS

            # Steady time: the bound is the caller's patience, on simulated time too.
            self._timer = self._node.create_timer(self._period_s, self._check,
                                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        return future

    def _check(self) -> None:
        now = time.monotonic()
        finished: list[tuple[ReadyFuture, bool]] = []
        still: list[tuple[Callable[[], bool], float, ReadyFuture]] = []
        for condition, deadline, future in self._waiting:
            if condition():
                finished.append((future, True))
            elif now >= deadline:
                finished.append((future, False))
                self.waits_timed_out += 1
            else:
                still.append((condition, deadline, future))
        self._waiting = still
        if not still and self._timer is not None:
            self._node.destroy_timer(self._timer)
            self._timer = None
        for future, held in finished:   # each request is answered from here
            future.set_result(held)

    # Any: the request and the response are of whichever service type the service is for.
    def answer_when_ready(self, service: Service, wait_for: Callable[[Any], ReadyFuture | None]) -> None:
        """Let ``service`` wait before it answers: ``wait_for(request)`` gives what a request
        waits for (an :meth:`until` future; None: nothing); the service's callback, as it is
        now, runs once that is done, and its answer goes out then."""
        callback = service.callback
        send_response = service.send_response
        name = service.srv_name

        def take(request: Any, response: Any) -> Any:
            future = wait_for(request)
            if future is None or future.done():
                return callback(request, response)
            return _Pending(future, callback, request, response)

        def answer(pending: _Pending, header: Any) -> None:
            try:
                response = pending.callback(pending.request, pending.response)
            except Exception as err:  # noqa: BLE001 - answered from a timer: the client still hears back
                self._node.get_logger().error(f"{name}: request failed: {err!r}")
                response = pending.response
                if hasattr(response, "message"):
                    response.message = f"request failed: {err}"
            send_response(response, header)

        def send_or_wait(response: Any, header: Any) -> None:
            if isinstance(response, _Pending):
                pending = response
                pending.future.add_done_callback(lambda: answer(pending, header))
            else:
                send_response(response, header)

        service.callback = take
        setattr(service, "send_response", send_or_wait)  # mypy refuses assigning to a method
