"""Collision counting (uam_drake.plant.contact_monitor): contact events
between the UAM and anything but the ground under its feet."""

import numpy as np

from uam_drake.analysis.station_response import StationSimulator
from uam_drake.plant.contact_monitor import (
    contact_rising_edges, offending_pairs)
from uam_drake.plant.station import MakeUamStation
from uam_drake.scenario import LoadScenario


def test_offending_pairs_hand_computed():
    uam = {1, 2, 3}
    allowed = {(1, 10)}            # foot 1 on the ground 10
    pairs = [(10, 1),              # allowed (either order)
             (2, 10),              # the arm on the ground: counts
             (20, 3),              # the rig on the body: counts, sorted
             (10, 20),             # not the UAM's
             (3, 20)]              # the same pair again
    assert offending_pairs(pairs, uam, allowed) == {(2, 10), (3, 20)}


def test_rising_edges_count_a_pair_once_until_released():
    last = {}
    new, last = contact_rising_edges(last, {(1, 2)}, 0.0, release=0.1)
    assert new == [(1, 2)] and last == {(1, 2): 0.0}
    # Still in contact, then a 0.05 s gap (chatter): no new event.
    new, last = contact_rising_edges(last, {(1, 2)}, 0.002, release=0.1)
    assert new == []
    new, last = contact_rising_edges(last, set(), 0.03, release=0.1)
    assert new == [] and last == {(1, 2): 0.002}
    new, last = contact_rising_edges(last, {(1, 2), (1, 3)}, 0.052,
                                     release=0.1)
    assert new == [(1, 3)]
    # Apart for 0.2 s > release: a second event.
    new, last = contact_rising_edges(last, {(1, 2)}, 0.252, release=0.1)
    assert new == [(1, 2)]


def _fly(text, phases):
    """Runs the station with a piecewise-constant base command
    [(duration, command)]; returns (station, context, monitor context)."""
    station = MakeUamStation(LoadScenario(text=text))
    simulator, context = StationSimulator(station)
    simulator.Initialize()
    port = station.GetInputPort("base_velocity_command")
    t = 0.0
    for duration, command in phases:
        port.FixValue(context, np.asarray(command, dtype=float))
        t += duration
        simulator.AdvanceTo(t)
    monitor = station.contact_monitor
    return station, context, monitor.GetMyContextFromRoot(context)


def test_take_off_and_touch_down_on_the_ground_count_nothing():
    station, context, mc = _fly(
        "station: {start: landed, render_camera: false}",
        [(0.5, (0, 0, 0, 0)), (2.0, (0, 0, 0.5, 0)),
         (4.0, (0, 0, -0.3, 0)), (1.0, (0, 0, 0, 0))])
    x = station.GetOutputPort("ground_truth.uam_state").Eval(context)
    assert abs(x[6] - 0.21) < 0.01       # back on its feet
    assert station.contact_monitor.Events(mc) == []
    np.testing.assert_array_equal(
        station.GetOutputPort("ground_truth.collisions").Eval(context),
        [0.0, 0.0])


def test_descending_onto_the_rig_counts_a_collision():
    # Hovering over the rig (its cube's top at z = 0.3 m), then down.
    station, context, mc = _fly(
        "station: {start: hovering, render_camera: false, "
        "initial_base_position: [1.6, 0.0, 0.9]}",
        [(4.0, (0, 0, -0.3, 0))])
    events = station.contact_monitor.Events(mc)
    assert len(events) >= 1
    assert all("target_rig" in a + b for _, a, b, _ in events)
    count, now = station.GetOutputPort("ground_truth.collisions").Eval(
        context)
    assert count == sum(n for *_, n in events) and now >= 1   # resting on it


def test_flying_into_the_rig_counts_a_collision():
    station, context, mc = _fly(
        "station: {start: hovering, render_camera: false, "
        "initial_base_position: [0.8, 0.0, 0.45]}",
        [(4.0, (0.3, 0, 0, 0))])
    events = station.contact_monitor.Events(mc)
    assert events and events[0][0] > 1.0
    assert any("target_rig" in a + b for _, a, b, _ in events)

