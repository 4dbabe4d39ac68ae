"""Service calls of ``msg-tools lifecycle`` and ``silc-cell ctl`` (``msg_tools.lifecycle.call_service``)
against a real rclpy service over DDS that loses every other response.

Fast DDS drops a response whose client reader the server has not matched yet (ros2/rmw_fastrtps#842);
here the server drops it on purpose (its callback raises, so no response goes out), which is what the
client sees then. A query sent again after ``resend_s`` gets its answer; a request sent once waits in
vain until its timeout.
"""
from __future__ import annotations

import threading
from contextlib import contextmanager


@contextmanager
def lossy_trigger_server(service: str):
    """A ``std_srvs/srv/Trigger`` server in its own context and thread: it drops requests 1, 3, 5, ...
    and answers the others with the request's number. Yields the list of request numbers it saw."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    from msg_tools.dds import apply_loopback_profile

    apply_loopback_profile()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("lossy_server", context=context)
    seen: list[int] = []

    class Dropped(Exception):
        pass

    def answer(request, response):
        seen.append(len(seen) + 1)
        if seen[-1] % 2:
            raise Dropped(seen[-1])
        response.success, response.message = True, f"answer to request {seen[-1]}"
        return response

    node.create_service(Trigger, service, answer)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            try:
                executor.spin_once(timeout_sec=0.05)
            except Dropped:
                pass          # the callback raised: this request gets no response

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield seen
    finally:
        stop.set()
        thread.join(timeout=10)
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_a_lost_response_is_asked_again_only_when_the_request_may_be_served_twice(ros_domain):
    from std_srvs.srv import Trigger

    from msg_tools.lifecycle import call_service
    from msg_tools.runtime import ros_node

    with lossy_trigger_server("/lossy/status") as seen, ros_node("client") as (node, flag):
        # sent again after 0.5 s: the second copy is answered
        answer = call_service(node, flag, Trigger, "/lossy/status", Trigger.Request(), timeout=60, resend_s=0.5)
        assert answer is not None and answer.message == "answer to request 2", (answer, seen)
        # sent once: its response is lost, and the call gives up at its timeout
        before = len(seen)
        assert call_service(node, flag, Trigger, "/lossy/status", Trigger.Request(), timeout=2.0) is None
        assert len(seen) == before + 1 and seen[-1] % 2 == 1, seen
