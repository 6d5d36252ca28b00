"""The lockstep barrier's bookkeeping without ROS: who acknowledges what, who lags, announcements, waiting."""

import threading
import time

from virdas_ros.bag.lockstep import Acknowledgement, AckTable, LockstepBarrier, LockstepSchedule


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


# --- the player's schedule and barrier -----------------------------------------------------------------------

MS = 1_000_000  # [ns]
START_NS = 1_700_000_000 * 1_000 * MS


def clocks_before(schedule: LockstepSchedule, log_time_ns: int) -> list[int]:
    return list(iter(lambda: schedule.next_clock_ns(log_time_ns), None))


def test_the_clock_steps_up_to_each_message_and_jumps_a_gap_to_a_step_before_it():
    schedule = LockstepSchedule(START_NS, 10 * MS, 1_000 * MS)
    assert schedule.start_pass() == START_NS
    assert clocks_before(schedule, START_NS) == []  # due at the first clock
    assert clocks_before(schedule, START_NS + 25 * MS) == [START_NS + 10 * MS, START_NS + 20 * MS, START_NS + 30 * MS]
    assert clocks_before(schedule, START_NS + 28 * MS) == []  # the clock is past it already
    assert schedule.skip_gap(START_NS + 500 * MS) is None  # under a second: stepped
    gap_ns = schedule.skip_gap(START_NS + 5_030 * MS)
    assert gap_ns == 5_000 * MS and schedule.clock_ns == START_NS + 5_020 * MS
    assert clocks_before(schedule, START_NS + 5_030 * MS) == [START_NS + 5_030 * MS]
    assert list(schedule.tail(25 * MS)) == [START_NS + 5_040 * MS, START_NS + 5_050 * MS, START_NS + 5_060 * MS]


def test_held_inputs_come_later_on_the_clock_and_a_loop_s_next_pass_a_step_after_the_last():
    schedule = LockstepSchedule(START_NS, 10 * MS, 1_000 * MS)
    schedule.start_pass()
    schedule.hold_inputs(50 * MS)
    assert clocks_before(schedule, START_NS + 10 * MS)[-1] == START_NS + 60 * MS
    schedule.next_pass()
    assert schedule.input_offset_ns == 70 * MS and schedule.start_pass() == START_NS + 70 * MS
    assert clocks_before(schedule, START_NS + 10 * MS) == [START_NS + 80 * MS]


class Graph:
    """The barrier's view of the graph: the nodes still there, the pause, what it republished and warned."""

    def __init__(self, acks: AckTable) -> None:
        self.alive = {"physics", "constraint_manager"}
        self.paused = False
        self.republished: list[int] = []
        self.warnings: list[str] = []
        self.stop = threading.Event()
        self.barrier = LockstepBarrier(acks, self.stop, 0.01, lambda: self.paused, lambda: self.alive,
                                       self.warnings.append, self.warnings.append)


def waiting(target, *args) -> tuple[threading.Thread, list]:
    result: list = []
    thread = threading.Thread(target=lambda: result.append(target(*args)), daemon=True)
    thread.start()
    return thread, result


def test_the_clock_barrier_opens_once_the_clock_and_the_newest_part_states_are_acted_on():
    acks = AckTable()
    graph = Graph(acks)
    acks.record(Acknowledgement("physics", "/clock", 0))
    acks.record(Acknowledgement("constraint_manager", "/parts/states", 0))
    thread, result = waiting(graph.barrier.wait, "/clock", 100, lambda: graph.republished.append(100), "/parts/states")
    acks.record(Acknowledgement("physics", "/clock", 100, part_states_ns=90))
    thread.join(0.2)
    assert thread.is_alive()  # the constraint manager has not seen the physics' newest states yet
    acks.record(Acknowledgement("constraint_manager", "/parts/states", 90))
    thread.join(5.0)
    assert result == [True] and graph.republished == []
    # without the part states' topic only the clock counts
    assert graph.barrier.wait("/clock", 100, lambda: None)


def test_a_node_that_announces_itself_again_gets_the_message_again_and_a_gone_one_is_forgotten():
    acks = AckTable()
    graph = Graph(acks)
    acks.record(Acknowledgement("physics", "/hand/spring", 40))
    acks.record(Acknowledgement("constraint_manager", "/hand/spring", 40))
    thread, result = waiting(graph.barrier.wait, "/hand/spring", 50, lambda: graph.republished.append(50))
    acks.record(Acknowledgement("physics", "/hand/spring", 0))  # restarted: it has not seen the message
    acks.record(Acknowledgement("physics", "/hand/spring", 50))
    graph.alive = {"physics"}  # the constraint manager left the graph
    thread.join(5.0)
    assert result == [True] and graph.republished[:1] == [50]
    assert acks.nodes() == {"physics"}


def test_a_paused_barrier_stays_closed_a_long_wait_is_reported_and_a_stop_ends_it(monkeypatch):
    import virdas_ros.bag.lockstep as lockstep

    monkeypatch.setattr(lockstep, "LONG_WAIT_S", 0.05)
    acks = AckTable()
    graph = Graph(acks)
    graph.paused = True
    acks.record(Acknowledgement("physics", "/clock", 10))
    thread, result = waiting(graph.barrier.wait, "/clock", 10, lambda: None)
    thread.join(0.1)
    assert thread.is_alive()  # acted on, but paused
    graph.paused = False
    thread.join(5.0)
    assert result == [True]
    thread, result = waiting(graph.barrier.wait, "/clock", 20, lambda: None)
    time.sleep(0.3)
    graph.stop.set()
    thread.join(5.0)
    assert result == [False]
    assert graph.warnings and graph.warnings[0].startswith("lockstep: waiting 0 s for physics to act on /clock at 0.000 s")


def test_the_player_waits_for_the_session_s_nodes_and_their_announcements_to_settle():
    acks = AckTable()
    graph = Graph(acks)
    thread, result = waiting(graph.barrier.wait_for_nodes, ["physics", "stiffness_controller"])
    acks.record(Acknowledgement("physics", "/clock", 0))
    acks.record(Acknowledgement("stiffness_controller", "/hand/pose", 0))
    acks.record(Acknowledgement("stiffness_controller", "/parts/states", 0))
    thread.join(5.0)
    assert result == [True] and graph.warnings == []
    graph.stop.set()
    assert not graph.barrier.wait_for_nodes(["absent"])
