"""The lockstep barrier's bookkeeping without ROS: who acknowledges what, who lags, announcements, waiting."""

import threading

from virdas_ros.bag.lockstep import Acknowledgement, AckTable


def test_a_topic_is_caught_up_once_every_node_acknowledging_it_has_acted_on_the_stamp():
    table = AckTable()
    table.record(Acknowledgement("stiffness_controller", "/hand/pose", 0))
    table.record(Acknowledgement("viewer", "/hand/pose", 0))
    assert table.lagging("/hand/pose", 10) == ["stiffness_controller", "viewer"]
    table.record(Acknowledgement("stiffness_controller", "/hand/pose", 10))
    assert table.lagging("/hand/pose", 10) == ["viewer"]
    table.record(Acknowledgement("viewer", "/hand/pose", 12))
    assert table.lagging("/hand/pose", 10) == []
    assert table.lagging("/glove/grasp", 10) == []  # nobody acknowledges it: nothing to wait for


def test_the_newest_part_states_are_those_the_clock_acknowledgers_announce():
    table = AckTable()
    assert table.newest_part_states_ns("/clock") == 0
    table.record(Acknowledgement("physics", "/clock", 100, part_states_ns=90))
    table.record(Acknowledgement("constraint_manager", "/parts/states", 80))
    assert table.newest_part_states_ns("/clock") == 90
    assert table.lagging("/parts/states", 90) == ["constraint_manager"]


def test_a_restarted_node_announces_itself_again_and_starts_over():
    table = AckTable()
    table.record(Acknowledgement("physics", "/clock", 0))
    assert table.rejoins("/clock") == 1
    table.record(Acknowledgement("physics", "/clock", 0))  # the same announcement heard twice
    table.record(Acknowledgement("physics", "/clock", 500))
    assert table.rejoins("/clock") == 1
    table.record(Acknowledgement("physics", "/clock", 0))  # the same name, a new process
    assert table.rejoins("/clock") == 2
    assert table.rejoins("/hand/pose") == 0
    assert table.lagging("/clock", 500) == ["physics"]


def test_forgotten_nodes_are_no_longer_waited_for():
    table = AckTable()
    table.record(Acknowledgement("physics", "/clock", 0))
    table.record(Acknowledgement("constraint_manager", "/parts/states", 0))
    table.forget({"constraint_manager"})
    assert table.nodes() == {"physics"}
    assert table.lagging("/parts/states", 10) == []


def test_wait_until_wakes_at_the_acknowledgement_and_times_out_without_one():
    table = AckTable()
    table.record(Acknowledgement("physics", "/clock", 0))
    assert not table.wait_until(lambda: not table.lagging("/clock", 5), timeout_s=0.05)
    acknowledger = threading.Thread(target=table.record, args=(Acknowledgement("physics", "/clock", 5),))
    acknowledger.start()
    assert table.wait_until(lambda: not table.lagging("/clock", 5), timeout_s=10.0)
    acknowledger.join()
