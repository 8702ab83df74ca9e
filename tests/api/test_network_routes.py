"""REST: the link impairment, global and per drone, applied to the runtime's Impairment live."""

from __future__ import annotations

from app.net.impairment import LinkImpairment
from tests.api.conftest import Harness

CLEAR = {"latency_ms": 0.0, "jitter_ms": 0.0, "loss_pct": 0.0}


def test_network_starts_clear(harness: Harness) -> None:
    assert harness.client.get("/api/network").json() == {
        "global": {"to_drone": CLEAR, "to_server": CLEAR}, "drones": {}}


def test_both_directions_at_once_and_partial_changes(harness: Harness) -> None:
    answer = harness.client.put("/api/network", json={"latency_ms": 40, "jitter_ms": 5, "loss_pct": 2.5})
    both = {"latency_ms": 40.0, "jitter_ms": 5.0, "loss_pct": 2.5}
    assert answer.json()["global"] == {"to_drone": both, "to_server": both}
    config = harness.runtime.impairment.global_config
    assert config.to_drone == LinkImpairment(40.0, 5.0, 2.5) and config.to_server == config.to_drone
    answer = harness.client.put("/api/network", json={"loss_pct": 0})
    assert answer.json()["global"]["to_server"] == {"latency_ms": 40.0, "jitter_ms": 5.0, "loss_pct": 0.0}


def test_one_direction_leaves_the_other(harness: Harness) -> None:
    answer = harness.client.put("/api/network", json={"to_drone": {"latency_ms": 100}})
    assert answer.status_code == 200
    config = harness.runtime.impairment.global_config
    assert config.to_drone.latency_ms == 100.0 and config.to_server.is_clear


def test_bad_network_settings_are_422(harness: Harness) -> None:
    for body, message in (
        ({"loss_pct": 150}, "loss_pct: Input should be less than or equal to 100"),
        ({"latency_ms": -1}, "latency_ms: Input should be greater than or equal to 0"),
        ({"latency_ms": 5, "to_drone": {"latency_ms": 5}}, "or to_drone/to_server"),
        ({}, "give latency_ms, jitter_ms or loss_pct"),
        ({"to_drone": {"delay": 3}}, "unknown field 'to_drone.delay'"),
    ):
        answer = harness.client.put("/api/network", json=body)
        assert answer.status_code == 422, body
        assert message in answer.json()["detail"], answer.json()
    assert harness.runtime.impairment.global_config.is_clear


def test_per_drone_override_and_its_removal(harness: Harness) -> None:
    drone_id = harness.join()
    other = harness.join()
    harness.client.put("/api/network", json={"latency_ms": 10})
    answer = harness.client.put(f"/api/network/drones/{drone_id}", json={"to_server": {"loss_pct": 30}})
    override = answer.json()["drones"][str(drone_id)]
    assert override["to_server"] == {"latency_ms": 10.0, "jitter_ms": 0.0, "loss_pct": 30.0}
    impairment = harness.runtime.impairment
    assert impairment.config_for(drone_id).to_server.loss_pct == 30.0
    assert impairment.config_for(other).to_server.loss_pct == 0.0
    assert harness.client.get("/api/network").json()["drones"] == {str(drone_id): override}
    answer = harness.client.delete(f"/api/network/drones/{drone_id}")
    assert answer.json()["drones"] == {}
    assert impairment.config_for(drone_id) == impairment.global_config


def test_per_drone_network_of_an_unknown_drone_is_404(harness: Harness) -> None:
    assert harness.client.put("/api/network/drones/7", json={"loss_pct": 1}).status_code == 404
    answer = harness.client.delete("/api/network/drones/7")
    assert answer.status_code == 404 and answer.json() == {"detail": "no drone with id 7"}
