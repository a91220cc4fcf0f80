"""GraphClient keeps serving after one of its callbacks raises (it used to go deaf for good)."""

from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from std_msgs.msg import String

from regrasp_bringup.client import CallTimeout, GraphClient

TOPIC = "/test_client/words"


def test_a_callback_that_raises_is_reported_and_later_messages_still_arrive(ros_domain: int) -> None:
    def callback(msg: String) -> None:
        if msg.data == "bad":
            raise ValueError("this callback refuses 'bad'")

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    sender = rclpy.create_node("test_client_sender", context=context)
    publisher = sender.create_publisher(String, TOPIC, 10)
    with GraphClient("test_client", domain=ros_domain) as client:
        client.watch(TOPIC, String, 10, callback=callback)
        try:
            deadline = time.monotonic() + 20.0
            while publisher.get_subscription_count() < 1:
                assert time.monotonic() < deadline, "the client's subscription never matched"
                time.sleep(0.05)
            publisher.publish(String(data="bad"))
            deadline = time.monotonic() + 20.0
            while client.callback_errors < 1:
                assert time.monotonic() < deadline, "the raising callback was never reported"
                time.sleep(0.05)
            publisher.publish(String(data="good"))
            arrived = client.latest(TOPIC, timeout=20.0, newer_than=1)
            assert arrived.data == "good"
            assert client.callback_errors == 1
        finally:
            sender.destroy_node()
            context.try_shutdown()


def test_a_latest_value_that_never_comes_times_out_with_the_topic_named(ros_domain: int) -> None:
    with GraphClient("test_client_quiet", domain=ros_domain) as client:
        client.watch("/test_client/silent", String)
        try:
            client.latest("/test_client/silent", timeout=0.2)
        except CallTimeout as exc:
            assert "/test_client/silent" in str(exc)
        else:
            raise AssertionError("latest() returned without a message")
