"""The rclpy-free names agree with the interface package and with the QoS module that re-exports them."""

from virdas_msgs.msg import AssemblyEvent

from virdas_ros.core.capture import EVENT_KINDS as CAPTURE_EVENT_KINDS
from virdas_ros.ros import names, topics
from virdas_ros.testing.imports import modules_loaded_by


def test_every_event_kind_of_the_message_has_its_name_and_number():
    constants = {attribute[len("KIND_"):].lower(): getattr(AssemblyEvent, attribute)
                 for attribute in dir(AssemblyEvent) if attribute.startswith("KIND_")}
    assert constants == names.EVENT_KIND_NUMBERS
    assert {number: name for name, number in constants.items()} == names.EVENT_KIND_NAMES


def test_the_core_capture_events_are_message_kinds():
    assert set(CAPTURE_EVENT_KINDS) <= set(names.EVENT_KIND_NUMBERS)


def test_the_topics_module_gives_the_same_names():
    for name in dir(names):
        if name.isupper() and isinstance(getattr(names, name), str):
            assert getattr(topics, name) == getattr(names, name), name


def test_the_names_import_without_rclpy():
    assert modules_loaded_by(["virdas_ros.ros.names"], ("rclpy",)) == []
