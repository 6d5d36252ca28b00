"""Every virdas_msgs message goes from one node to another over DDS unchanged."""

import math

import pytest

import virdas_msgs.msg as virdas_messages
from virdas_ros.ros.messages import message_to_dict, message_to_yaml, message_type_name

MESSAGE_CLASSES = sorted(
    (cls for cls in vars(virdas_messages).values() if isinstance(cls, type) and hasattr(cls, "get_fields_and_field_types")),
    key=lambda cls: cls.__name__,
)


def filled(cls, seed: int = 1):
    """An instance of cls whose every field holds a distinct non-default value."""
    message = cls()
    for index, (name, type_text) in enumerate(message.get_fields_and_field_types().items()):
        value = seed * 10 + index + 1
        current = getattr(message, name)
        if type_text.startswith("sequence<") or type_text.endswith("]"):
            element = type_text.removeprefix("sequence<").removesuffix(">")
            if element == "string":
                setattr(message, name, [f"{name}-{value}", "second"])
            elif "/" in element:
                element_cls = type(filled_from_name(element, value))
                setattr(message, name, [filled(element_cls, value), filled(element_cls, value + 1)])
            else:
                setattr(message, name, [float(value), float(value + 1)] if "double" in element else [value, value + 1])
        elif hasattr(type(current), "get_fields_and_field_types"):
            setattr(message, name, filled(type(current), value))
        elif isinstance(current, bool):
            setattr(message, name, True)
        elif isinstance(current, float):
            setattr(message, name, value + 0.25)
        elif isinstance(current, int):
            setattr(message, name, value % 200)
        elif isinstance(current, str):
            setattr(message, name, f"{name}-{value}")
    return message


def filled_from_name(type_text: str, value: int):
    from virdas_ros.ros.messages import message_type_from_name

    package, name = type_text.split("/")[0], type_text.split("/")[-1]
    return filled(message_type_from_name(f"{package}/msg/{name}"), value)


def test_the_interface_package_has_the_designed_messages():
    names = {cls.__name__ for cls in MESSAGE_CLASSES}
    assert {
        "AssemblyConstraint", "JointSpec", "JointSpecArray", "ContactConstraint",
        "ContactConstraintArray", "PartState", "PartStateArray", "StiffnessState",
        "AssemblyEvent", "GraspState",
    } <= names


@pytest.mark.parametrize("message_class", MESSAGE_CLASSES, ids=lambda cls: cls.__name__)
def test_custom_message_round_trip_between_two_nodes(ros_graph, message_class):
    talker = ros_graph.create_node("talker")
    listener = ros_graph.create_node("listener")
    received = []
    topic = f"/round_trip/{message_class.__name__.lower()}"
    publisher = talker.create_publisher(message_class, topic, 10)
    listener.create_subscription(message_class, topic, received.append, 10)
    sent = filled(message_class)

    assert ros_graph.spin_until(lambda: publisher.get_subscription_count() > 0, 10.0)

    def published_and_received():
        if not received:
            publisher.publish(sent)
        return bool(received)

    assert ros_graph.spin_until(published_and_received, 10.0)
    assert message_to_dict(received[0]) == message_to_dict(sent)
    assert message_type_name(received[0]) == f"virdas_msgs/msg/{message_class.__name__}"


def test_message_to_yaml_renders_nested_fields_and_nan():
    from virdas_msgs.msg import StiffnessState

    state = StiffnessState(part="peg", displacement_ratio=math.nan, force_n=1.5)
    state.header.frame_id = "scene"
    text = message_to_yaml(state)
    assert "header:\n  stamp:\n    sec: 0" in text
    assert "  frame_id: scene" in text
    assert "part: peg" in text
    assert "displacement_ratio: .nan" in text
    assert "force_n: 1.5" in text
