"""The SITL lands as the autopilots decide a landing: the land detectors of
uam_drake.sitl.land_detector (PX4's MulticopterLandDetector, ArduCopter's
update_land_detector) read the thrust and the motion, not the height above
the take-off point. On the real station in simulated time (no wall clock):
a vehicle propped on a box and one with its arm on the target rig are
detected landed and disarmed, and reported as landed on something; and the
detectors' thresholds, stage by stage, on synthetic states."""

import math

import numpy as np
import pytest

from uam_drake.plant.config import ObstacleConfig
from uam_drake.scenario import Scenario
from uam_drake.sitl import px4
from uam_drake.sitl.commander import VehicleState
from uam_drake.sitl.land_detector import (
    ArduCopterLandDetector, Hysteresis, Px4LandDetector)
from uam_drake.sitl.px4_tables import DEFAULT_PARAMS

VEL = 3527  # SET_POSITION_TARGET type mask: vx, vy, vz only
# The station flights share a worker (each is a few seconds of CPU).
pytestmark = pytest.mark.xdist_group("sitl station flights")


def _vehicle(autopilot, box=None):
    from uam_drake.sitl.vehicle import SitlVehicle
    scenario = Scenario()
    scenario.station.render_camera = False
    if box is not None:
        obstacle = ObstacleConfig(shape="box", size=[0.8, 0.8, box[2]])
        obstacle.pose.translation = [box[0], box[1], box[2] / 2.0]
        scenario.station.obstacles = [obstacle]
    vehicle = SitlVehicle(scenario, "udpout:127.0.0.1:9",
                          autopilot=autopilot, realtime_rate=0.0)
    # The simulated clock alone: between steps SimClock moves on with the
    # wall clock (for the endpoint's threads); frozen here, every time the
    # commander sees is the simulator's, and the flight is repeatable.
    vehicle.clock._wall = lambda: 0.0
    return vehicle.initialize()


def _run(vehicle, seconds, each=None):
    end = vehicle.clock() + seconds
    while vehicle.clock() < end - 1e-9:
        if each is not None:
            each()
        vehicle.advance()


def _fly_and_land(vehicle, velocity, seconds):
    """Take off to about 1 m, fly ``velocity`` (NED) for ``seconds``, stop,
    land (PX4: offboard then NAV_LAND; ArduCopter: GUIDED take-off, then
    LAND); returns the simulated time of the landing command."""
    c = vehicle.commander
    now = vehicle.clock

    def sp(v):
        return lambda: c.setpoint(now(), px4.MAV_FRAME_LOCAL_NED, VEL,
                                  (0, 0, 0), v)
    if vehicle.autopilot == "px4":
        # (a shorter wait before the landing disarm, as the flight is)
        c.params["COM_DISARM_LAND"] = 0.5
        sp((0, 0, -1.0))()
        assert c.set_mode(now(), 1, px4.MAIN_OFFBOARD, 0) == 0
        assert c.arm(now(), True) == 0
        _run(vehicle, 0.9, sp((0, 0, -1.0)))
        _run(vehicle, 0.6, sp((0, 0, 0)))
    else:
        assert c.set_mode(now(), 1, 4) == 0           # GUIDED
        assert c.arm(now(), True) == 0
        assert c.handle_command(now(), 22, [0] * 6 + [0.8]) == 0
        _run(vehicle, 4.5)
    _run(vehicle, seconds, sp(velocity))
    _run(vehicle, 0.6, sp((0, 0, 0)))
    assert not c.landed and c.armed
    c.pop_messages()
    t_land = now()
    if vehicle.autopilot == "px4":
        assert c.handle_command(now(), 21, [0] * 7) == 0
    else:
        assert c.set_mode(now(), 1, 9) == 0           # LAND
    return t_land


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_propped_on_a_box_is_landed_and_disarmed(autopilot):
    """A box 0.3 m high 1.2 m east of the take-off point: the vehicle flies
    over it and lands on it, 0.3 m above the take-off height."""
    vehicle = _vehicle(autopilot, box=(0.0, -1.2, 0.3))
    try:
        c = vehicle.commander
        t_land = _fly_and_land(vehicle, (0.0, 0.5, 0.0), 2.4)
        _run(vehicle, 6.0, lambda: None)
        texts = [text for _, text in c.pop_messages()]
        assert not c.armed and c.landed, (texts, c.mode_name)
        height = -float(c.state.position[2])
        assert height == pytest.approx(0.3, abs=0.03)
        if autopilot == "px4":
            assert texts[-2:] == ["Landing detected\t",
                                  "Disarmed by landing\t"]
        else:
            assert texts[-1] == "Disarming motors"
        (landing,) = vehicle.landings
        assert landing["on_object"] and vehicle.stats["landed_on_object"]
        assert landing["height"] == pytest.approx(0.3, abs=0.03)
        assert any("obstacle_0" in name for name in landing["contacts"])
        assert t_land < landing["time"] < t_land + 6.0
    finally:
        vehicle.stop()


def test_arm_on_the_rig_is_landed_and_disarmed_px4():
    """The issue's flow: take off, forward 1.4 m toward the rig, land: the
    arm and the feet come to rest on the rig, the base 8 cm above the
    ground (a height-based detector stays in LANDING); PX4's detector
    lands, COM_DISARM_LAND disarms, and the SITL reports landing on the
    rig."""
    vehicle = _vehicle("px4")
    try:
        c = vehicle.commander
        _fly_and_land(vehicle, (0.5, 0.0, 0.0), 2.8)
        _run(vehicle, 5.0, lambda: None)
        texts = [text for _, text in c.pop_messages()]
        assert not c.armed, (texts, c.landed_state)
        assert "Disarmed by landing\t" in texts
        (landing,) = vehicle.landings
        # (above the ground: resting on the rig, not the feet on the ground)
        assert 0.05 < landing["height"] < 0.2, landing
        assert landing["on_object"]
        assert any("target_rig" in name for name in landing["contacts"])
    finally:
        vehicle.stop()


# -- the detectors on synthetic states -----------------------------------------

def _s(vz=0.0, thrust=0.5, hover=0.434, floor=0.0357, rates=(0, 0, 0),
       vxy=(0.0, 0.0), tilt=0.0):
    return VehicleState(velocity=np.array([vxy[0], vxy[1], vz]),
                        attitude=np.array([tilt, 0.0, 0.0]),
                        rates=np.array(rates, float), thrust=thrust,
                        thrust_floor=floor, hover_thrust=hover)


def test_hysteresis_as_px4():
    h = Hysteresis(False, time_from_false=0.3)
    h.set_state_and_update(True, 1.0)
    assert not h.state
    h.set_state_and_update(True, 1.29)
    assert not h.state
    h.set_state_and_update(True, 1.3)
    assert h.state
    h.set_state_and_update(False, 1.31)       # out at once
    assert not h.state
    h.set_state_and_update(True, 1.4)
    h.set_state_and_update(False, 1.5)        # a break restarts the wait
    h.set_state_and_update(True, 1.6)
    h.set_state_and_update(True, 1.89)
    assert not h.state


def _px4_airborne(params):
    d = Px4LandDetector()
    d.update(0.0, params, True, _s(vz=-1.0, thrust=0.6), -1.0)   # climbing
    assert not (d.ground_contact or d.maybe_landed or d.landed)
    return d


def test_px4_stages_follow_thrust_thresholds_not_height():
    params = dict(DEFAULT_PARAMS)
    # Hover estimate 0.434 valid in flight: low thrust at MPC_THR_MIN +
    # 0.6 (0.434 − MPC_THR_MIN) = 0.12 + 0.1884 = 0.3084; maybe-landed at
    # 0.12 + 0.0314 = 0.1514.
    low, minimum = 0.12 + 0.6 * 0.314, 0.12 + 0.1 * 0.314
    trig = params["LNDMC_TRIG_TIME"] / 3.0
    d = _px4_airborne(params)
    t = 1.0
    # Just over the low-thrust threshold, resting, descending commanded:
    # no ground contact, ever.
    for k in range(30):
        d.update(t + 0.05 * k, params, True, _s(thrust=low + 0.005), 0.7)
    assert not d.ground_contact
    # Just under it: ground contact after LNDMC_TRIG_TIME / 3.
    t = 3.0
    d.update(t, params, True, _s(thrust=low - 0.005), 0.7)
    d.update(t + trig - 0.01, params, True, _s(thrust=low - 0.005), 0.7)
    assert not d.ground_contact
    d.update(t + trig, params, True, _s(thrust=low - 0.005), 0.7)
    assert d.ground_contact and not d.maybe_landed
    # Not commanded down (set-point under 0.9 MPC_LAND_SPEED): none.
    d2 = _px4_airborne(params)
    for k in range(30):
        d2.update(1.0 + 0.05 * k, params, True, _s(thrust=0.2), 0.62)
    assert not d2.ground_contact
    # Maybe landed needs the thrust under 0.1514, then landed one stage
    # later.
    t = t + trig
    d.update(t + 0.05, params, True, _s(thrust=minimum + 0.005), 0.7)
    d.update(t + 1.0, params, True, _s(thrust=minimum + 0.005), 0.7)
    assert not d.maybe_landed
    t = t + 1.1
    d.update(t, params, True, _s(thrust=minimum - 0.005), 0.7)
    d.update(t + trig, params, True, _s(thrust=minimum - 0.005), 0.7)
    assert d.maybe_landed and not d.landed
    d.update(t + 2 * trig, params, True, _s(thrust=minimum - 0.005), 0.7)
    assert d.landed
    # Moving vertically leaves every stage at once (the land phase's
    # widened threshold 2.5 LNDMC_Z_VEL_MAX = 0.625 m/s).
    d.update(t + 2 * trig + 0.01, params, True,
             _s(vz=-0.6, thrust=minimum - 0.005), 0.7)
    assert d.landed
    d.update(t + 2 * trig + 0.02, params, True,
             _s(vz=-0.65, thrust=minimum - 0.005), 0.7)
    assert not (d.ground_contact or d.maybe_landed or d.landed)


def test_px4_rotation_and_unknown_thrust_prevent_landing():
    params = dict(DEFAULT_PARAMS)
    d = _px4_airborne(params)
    spin = math.radians(params["LNDMC_ROT_MAX"]) * 1.1
    for k in range(40):
        d.update(1.0 + 0.05 * k, params, True,
                 _s(thrust=0.05, rates=(spin, 0, 0)), 0.7)
    assert d.ground_contact and not d.maybe_landed
    d = _px4_airborne(params)
    for k in range(40):
        d.update(1.0 + 0.05 * k, params, True, _s(thrust=math.nan), 0.7)
    assert not d.ground_contact


def test_ardupilot_lower_limit_and_timing():
    d = ArduCopterLandDetector()
    d.set_landed(False)
    # floor 0.0357, hover 0.434: the lower limit is under 0.0357 + 0.125 ×
    # 0.3983 = 0.0855.
    limit = 0.0357 + 0.125 * (0.434 - 0.0357)
    for k in range(300):
        d.update(0.01 * k, True, _s(thrust=limit + 0.002), True)
    assert not d.landed and not d.lower_limit
    t0 = 3.0
    assert not d.update(t0, True, _s(thrust=limit - 0.002), True)
    d.update(t0 + 0.19, True, _s(thrust=limit - 0.002), True)
    assert not d.landed_maybe
    d.update(t0 + 0.2, True, _s(thrust=limit - 0.002), True)
    assert d.landed_maybe and not d.landed
    # No descent demanded (the throttle mix is not at its minimum): the
    # count restarts.
    d.update(t0 + 0.5, True, _s(thrust=limit - 0.002), False)
    assert not d.landed_maybe
    t0 = 4.0
    d.update(t0, True, _s(thrust=limit - 0.002), True)
    assert not d.update(t0 + 0.99, True, _s(thrust=limit - 0.002), True)
    assert d.update(t0 + 1.0, True, _s(thrust=limit - 0.002), True)
    assert d.landed
    # Tilted over 30°, moving at 1 m/s: never landed.
    for bad in (_s(thrust=0.0, tilt=math.radians(31)), _s(thrust=0.0,
                                                          vz=1.0)):
        d = ArduCopterLandDetector()
        d.set_landed(False)
        for k in range(200):
            d.update(0.01 * k, True, bad, True)
        assert not d.landed
