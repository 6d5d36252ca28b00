"""`virdas view` and `virdas run --view`: the options, and bad input as one line (no traceback)."""

from __future__ import annotations

import argparse
from pathlib import Path

from virdas_ros.cli.main import main
from virdas_ros.cli.view import add_view_arguments, view_parameters

REPOSITORY = Path(__file__).resolve().parents[2]


def parse(*argv: str, with_view_flag: bool = True) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_view_arguments(parser, with_view_flag=with_view_flag)
    return parser.parse_args(list(argv))


def test_no_view_unless_asked_and_the_hand_or_foxglove_imply_it():
    assert view_parameters(parse()) is None
    assert view_parameters(parse("--view")) == {"host": "127.0.0.1", "port": 8080, "max_rate_hz": 30.0,
                                                "virtual_hand": False, "foxglove": False, "foxglove_port": 8765}
    assert view_parameters(parse("--virtual-hand"))["virtual_hand"] is True
    assert view_parameters(parse("--foxglove", "--foxglove-port", "9000"))["foxglove_port"] == 9000
    # `virdas view` has no --view flag: it is the view.
    assert view_parameters(parse("--port", "8081", with_view_flag=False))["port"] == 8081


def test_the_virtual_hand_with_a_bag_is_refused_in_one_line(capsys):
    code = main(["run", str(REPOSITORY / "scenes" / "peg_in_hole.yaml"), "--bag", str(REPOSITORY / "bags" / "peg_in_hole.mcap"),
                 "--virtual-hand", "--quiet"])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and error == ["virdas run: error: the virtual hand drives the hand itself: it cannot be used with a bag"]


def test_a_missing_scene_is_one_line(capsys, tmp_path):
    code = main(["view", str(tmp_path / "none.yaml")])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and error[0].startswith("virdas view: error:") and "none.yaml" in error[0], error


def _alive_children() -> list:
    import psutil

    return [child for child in psutil.Process().children(recursive=True) if child.is_running()
            and child.status() != psutil.STATUS_ZOMBIE]


def test_a_view_that_cannot_start_is_one_line_and_leaves_no_process(capfd):
    # The view is a process of its own: its parameters are checked there, and its refusal ends the session.
    code = main(["run", str(REPOSITORY / "scenes" / "peg_in_hole.yaml"), "--view", "--port", "70000", "--quiet"])
    error = capfd.readouterr().err.strip().splitlines()
    assert code == 2, error
    assert error[-1] == ("virdas run: error: the web view did not start: "
                         "parameter port must be a TCP port (0 to 65535), got 70000"), error
    assert _alive_children() == []


def test_a_session_that_fails_after_its_view_started_stops_the_view(capfd, port, tmp_path):
    code = main(["run", str(REPOSITORY / "scenes" / "peg_in_hole.yaml"), "--bag", str(tmp_path / "none.mcap"),
                 "--view", "--port", str(port), "--quiet"])
    error = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and error[-1].startswith("virdas run: error:") and "none.mcap" in error[-1], error
    assert _alive_children() == []
