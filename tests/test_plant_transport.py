"""What plant_node's process talks over (``RunRequest.plant_transport``,
``FLEXARM_PLANT_TRANSPORT``): shared memory in lockstep by default, UDP in realtime.

The maps each process holds with either transport, the two bags compared value by value,
and the plant going on after its readers stop, are in ``tests/test_faults.py``; here are
the rules and the refusals."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from flexarm_ros.model.schema import ConfigError
from flexarm_ros.ros.dds_profile import PLANT_TRANSPORT_VARIABLE, plant_shared_memory
from flexarm_ros.runs.request import RunRequest
from flexarm_ros.runs.scenarios import load_scenario


def _request(**kw: object) -> RunRequest:
    return RunRequest(load_scenario("pd"), REPO / "config" / "paper.yaml", Path("/tmp"),
                      **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("asked, expected", [
    (dict(), True), (dict(grouped=True), True), (dict(realtime=True), False),
    (dict(plant_transport="udp"), False),
    (dict(realtime=True, plant_transport="shared-memory"), True)])
def test_auto_is_shared_memory_in_lockstep_and_udp_in_realtime(
        asked: dict[str, object], expected: bool) -> None:
    assert _request(**asked).plant_shared_memory is expected


def test_the_summary_names_the_transport_only_where_the_plant_has_a_process() -> None:
    from flexarm_ros.runs.orchestrator import _plant_transport

    assert _plant_transport(_request()) == "shared memory"
    assert _plant_transport(_request(realtime=True)) == "UDP"
    assert _plant_transport(_request(in_process=True)) == ""
    assert _plant_transport(_request(realtime=True, external_plant=True)) == ""


@pytest.mark.parametrize("value, expected", [(None, False), ("udp", False),
                                             ("shared-memory", True)])
def test_the_plants_variable_says_its_transport(value: str | None, expected: bool) -> None:
    env = {} if value is None else {PLANT_TRANSPORT_VARIABLE: value}
    assert plant_shared_memory(env) is expected


def test_another_transport_is_refused_in_one_line() -> None:
    from flexarm_ros.runs.orchestrator import check

    with pytest.raises(ConfigError) as err:
        check(_request(plant_transport="tcp"))
    assert str(err.value) == ("--plant-transport 'tcp'; allowed: auto, shared-memory or "
                              "udp")
    with pytest.raises(ConfigError) as err:
        plant_shared_memory({PLANT_TRANSPORT_VARIABLE: "shm"})
    assert str(err.value) == ("FLEXARM_PLANT_TRANSPORT='shm'; allowed: udp or "
                              "shared-memory")


def test_a_plant_node_with_another_transport_exits_2_in_one_line() -> None:
    res = subprocess.run([sys.executable, "-m", "plant_node.plant_node"],
                         capture_output=True, text=True, cwd=REPO, timeout=60,
                         env={**os.environ, PLANT_TRANSPORT_VARIABLE: "tcp"})
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        "plant_node: error: FLEXARM_PLANT_TRANSPORT='tcp'; allowed: udp or shared-memory"]
