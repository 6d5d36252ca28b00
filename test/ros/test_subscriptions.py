"""Taking what waits on a subscription, also on one whose destruction was requested."""

from __future__ import annotations

from geometry_msgs.msg import PoseStamped

from virdas_ros.ros.subscriptions import message_waiting, take_waiting
from virdas_ros.ros.topics import STREAM_QOS


def test_the_waiting_messages_are_taken_in_order_and_none_from_a_destroyed_subscription(ros_graph):
    node = ros_graph.create_node("taker")
    subscription = node.create_subscription(PoseStamped, "/taken", lambda message: None, STREAM_QOS)
    ros_graph.executor.remove_node(node)  # nothing takes them but the test
    publisher = ros_graph.create_node("sender").create_publisher(PoseStamped, "/taken", STREAM_QOS)
    assert ros_graph.spin_until(lambda: publisher.get_subscription_count() > 0, 10.0)
    for k in range(3):
        message = PoseStamped()
        message.pose.position.x = float(k)
        publisher.publish(message)
    assert ros_graph.spin_until(lambda: message_waiting(subscription, ros_graph.context), 5.0)
    taken: list[float] = []
    assert ros_graph.spin_until(lambda: taken.extend(m.pose.position.x for m in take_waiting(subscription)) or len(taken) == 3,
                                5.0)
    assert taken == [0.0, 1.0, 2.0]
    publisher.publish(PoseStamped())
    assert ros_graph.spin_until(lambda: message_waiting(subscription, ros_graph.context), 5.0)
    node.destroy_subscription(subscription)
    assert list(take_waiting(subscription)) == []  # an executor may still run its callback: no error there
