"""The autopilot's input guards, watchdog, failsafe, reference loss and lockstep queue (no ROS).

:class:`GuardedAutopilot` takes stamps and clock readings as numbers; a recorder stands in
for the node's publishers and diagnostics. Expectations are worked out by hand from the
parameters (rate-limited ramps, counts per reason), not read back from the class.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from conftest import CONFIG_DIR

from auv_controllers.autopilot import AutopilotOutput, DepthAutopilot
from auv_controllers.guards import (
    CAGE_QUEUE_LENGTH,
    GuardConfig,
    GuardedAutopilot,
    fields_from_message,
)
from auv_controllers.settings import AutopilotSettings
from auv_dynamics.model import load_vehicle
from auv_dynamics.odometry import OdometryFields, fields_from_state

MS = 1_000_000
"""ns per ms."""
MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")


class Recorder:
    """The :class:`~auv_controllers.guards.GuardOutputs` of a test: everything it was sent."""

    def __init__(self) -> None:
        self.commands: list[float] = []
        self.estimates: list[int] = []
        self.reports: list[tuple[str, str]] = []
        self.refreshes = 0
        self.logs: list[tuple[str, str]] = []
        self.captures: list[bool] = []
        self.holds: list[int] = []

    def publish_hold(self, t_ns: int) -> None:
        self.holds.append(t_ns)

    def publish_capture(self, ready: bool) -> None:
        self.captures.append(ready)

    def publish_command(self, plane: float) -> None:
        self.commands.append(plane)

    def publish_estimate(self, t_ns: int, output: AutopilotOutput) -> None:
        self.estimates.append(t_ns)

    def report(self, level: str, message: str) -> None:
        self.reports.append((level, message))

    def refresh(self) -> None:
        self.refreshes += 1

    def log(self, level: str, message: str) -> None:
        self.logs.append((level, message))


def guarded(
    sync: bool = False, engaged: bool = True, **config
) -> tuple[GuardedAutopilot, Recorder]:
    settings = AutopilotSettings(mode="lq_servo", cage_estimator="latest", capture_time=0.0)
    outputs = Recorder()
    base = GuardConfig(plane_limit=MODEL.plane_limit, plane_rate_limit=MODEL.plane_rate_limit)
    return GuardedAutopilot(
        DepthAutopilot(MODEL, settings),
        replace(base, **config),
        outputs,
        sync=sync,
        engaged=engaged,
    ), outputs


def at_depth(z: float, theta: float = 0.0, **changes) -> OdometryFields:
    return replace(fields_from_state([0.0, theta, 0.0, z], MODEL.forward_speed), **changes)


def run(
    g: GuardedAutopilot,
    start_ms: int,
    stop_ms: int,
    z: float = 10.0,
    cage: float | None = 10.0,
    period_ms: int = 10,
) -> None:
    """Odometry at ``z`` (and the cage at ``cage``) every ``period_ms``, arriving at its stamp."""
    for t in range(start_ms, stop_ms, period_ms):
        if cage is not None:
            g.cage(t * MS, cage, 0.0, t * MS)
        g.odometry(t * MS, at_depth(z), t * MS)


def test_state_exists_before_any_input():
    g, out = guarded()
    figures = g.figures()
    assert (figures["steps"], figures["failsafe"], figures["reference_lost"]) == (0, False, False)
    assert figures["plane_cmd_rad"] == 0.0 and figures["saturated_fraction"] == 0.0
    assert figures["measured_states"] == "q,theta,w,z" and g.level == "WARN"
    g.watchdog(10_000 * MS)  # no odometry ever: nothing to time out
    assert out.commands == [] and not g.failsafe_active


def test_failsafe_after_input_timeout_ramps_to_the_surface_plane_then_recovers():
    g, out = guarded(failsafe="surface", surface_plane_angle=-0.2, input_timeout=0.5)
    run(g, 10, 1010, z=10.0, cage=11.0)  # 1 m above the cage
    assert len(out.commands) == 100 and not g.failsafe_active
    last_arrival_ms, held = 1000, g.last_command
    # the watchdog at exactly input_timeout after the last arrival does nothing (age <= timeout)
    g.watchdog((last_arrival_ms + 500) * MS)
    assert len(out.commands) == 100 and not g.failsafe_active
    ticks = [last_arrival_ms + 500 + 50 * k for k in range(1, 21)]
    for t in ticks:
        g.watchdog(t * MS)
    step = MODEL.plane_rate_limit * 0.05  # rad per watchdog tick
    assert abs(held + 0.2) > 2 * step  # the ramp to -0.2 takes several ticks
    ramp = out.commands[100:]
    expected = [
        max(-0.2, held - step * k) if held > -0.2 else min(-0.2, held + step * k)
        for k in range(1, len(ticks) + 1)
    ]
    assert ramp == pytest.approx(expected, abs=1e-12)
    assert ramp[-1] == pytest.approx(-0.2)
    assert g.failsafe_active and g.figures()["failsafe"] is True
    errors = [m for level, m in out.reports if level == "ERROR"]
    assert errors == [
        "no odometry for 0.55 s: failsafe surface (-0.200 rad)"
    ]  # once, at the first tick
    # recovery: any stamp (even one older than the last taken) resumes, from the failsafe plane
    g.odometry(900 * MS, at_depth(10.0), ticks[-1] * MS + 1)
    assert not g.failsafe_active
    jump = out.commands[-1] - (-0.2)
    assert g.recovery_jump == pytest.approx(jump)
    assert abs(jump) <= MODEL.plane_rate_limit * 0.01 + 1e-12  # one 10 ms rate-limit step
    assert out.reports[-1][0] == "OK" and "odometry back" in out.reports[-1][1]


def test_neutral_failsafe_goes_to_zero_within_the_plane_limit():
    g, out = guarded(failsafe="neutral", input_timeout=0.1, plane_limit=0.2)
    g.autopilot.apply_settings(
        g.autopilot.settings.with_changes(plane_limit=0.2)
    )  # both, as the node does
    run(g, 10, 300, z=5.0, cage=10.0)  # 5 m above: the law wants the full limit
    assert max(abs(c) for c in out.commands) == pytest.approx(0.2)
    held = g.last_command
    assert abs(held) == pytest.approx(0.2)
    for k in range(1, 6):
        g.watchdog((290 + 100 + 50 * k) * MS)
    assert out.commands[-5:] == pytest.approx(
        [math.copysign(v, held) for v in (0.15, 0.1, 0.05, 0.0, 0.0)], abs=1e-12
    )


def test_dropped_inputs_are_counted_by_reason_and_warned_once_per_reason():
    g, out = guarded(sim_time=False, input_timeout=0.5)
    run(g, 10, 100)  # 9 good steps, the last stamped 90 ms
    n = len(out.commands)
    bad = [
        (100, at_depth(math.nan)),  # non-finite
        (110, at_depth(2000.0)),  # outside [-5, 1000] m
        (120, at_depth(-6.0)),
        (130, at_depth(10.0, theta=math.radians(61.0))),  # |pitch| > 60 deg
        (
            140,
            at_depth(10.0, frame_id="odom_ned", child_frame_id="base_link_flu"),
        ),  # mixed conventions
        (0, at_depth(10.0)),  # zero stamp in real time
        (90, at_depth(10.0, linear_z=0.1)),  # duplicate stamp, other fields
        (50, at_depth(10.0)),  # out of order
        (700, at_depth(10.0)),  # 610 ms ahead of the last, while messages keep arriving
    ]
    for t, fields in bad:
        g.odometry(t * MS, fields, 150 * MS)
    assert len(out.commands) == n  # none answered
    assert dict(g.dropped) == {
        "pose.pose.position.z": 3,
        "pose.pose.orientation": 1,
        "header.frame_id/child_frame_id": 1,
        "header.stamp": 4,
    }
    warnings = [
        m for level, m in out.reports if level == "WARN" and m.startswith("dropped odometry")
    ]
    assert [w.split(": ")[1] for w in warnings] == [
        "pose.pose.position.z",
        "pose.pose.orientation",
        "header.frame_id/child_frame_id",
        "header.stamp",
    ]
    assert warnings[0] == "dropped odometry: pose.pose.position.z: not finite (nan)"
    assert g.figures()["dropped[header.stamp]"] == 4
    g.odometry(100 * MS, at_depth(10.0), 160 * MS)  # good again: answered
    assert len(out.commands) == n + 1


def test_zero_stamp_is_legitimate_under_sim_time():
    g, out = guarded(sim_time=True)
    g.cage(0, 10.0, 0.0, 0)
    g.odometry(0, at_depth(10.0), 0)
    assert len(out.commands) == 1 and not g.dropped


def test_a_repeated_message_is_ignored_not_dropped():
    g, out = guarded()
    run(g, 10, 50)
    n, reports = len(out.commands), len(out.reports)
    g.odometry(40 * MS, at_depth(10.0), 60 * MS)  # the very message taken last, again
    g.odometry(40 * MS, at_depth(10.0), 70 * MS)
    assert len(out.commands) == n and g.repeated_odometry == 2 and not g.dropped
    assert len(out.reports) == reports


def test_reference_hold_and_standoff_and_recovery():
    g, out = guarded(reference_timeout=0.2)
    g.odometry(10 * MS, at_depth(7.5), 10 * MS)  # before the first cage sample
    assert out.reports[-1] == ("WARN", "no cage sample yet: holding 7.50 m")
    assert g.reference_lost
    g.cage(20 * MS, 12.0, 0.0, 20 * MS)
    assert out.reports[-1] == ("OK", "cage reference back") and not g.reference_lost
    run(g, 30, 200, z=12.0, cage=12.25)
    # the cage stops, the odometry goes on: lost once reference_timeout passed since its arrival
    last_cage = 190
    g.odometry((last_cage + 200) * MS, at_depth(12.0), (last_cage + 200) * MS)
    assert not g.reference_lost
    g.odometry((last_cage + 210) * MS, at_depth(12.0), (last_cage + 210) * MS + 1)
    assert g.reference_lost and out.reports[-1] == (
        "WARN",
        "no cage reference for 0.2 s: holding 12.25 m",
    )

    s, out_s = guarded(reference_timeout=0.2, reference_loss="standoff", standoff_depth=5.0)
    run(s, 10, 100, z=12.0, cage=12.0)
    s.odometry(400 * MS, at_depth(12.0), 400 * MS)
    assert out_s.reports[-1] == ("WARN", "no cage reference for 0.2 s: holding 5.00 m")
    assert s.autopilot.reference_estimator.holding


def test_lockstep_answers_only_with_the_cage_sample_of_the_same_stamp():
    odometry_first, a = guarded(sync=True, sim_time=True)
    cage_first, b = guarded(sync=True, sim_time=True)
    for t in range(0, 200, 10):
        cage = 10.0 + 0.5 * math.sin(t / 100)
        odometry_first.odometry(t * MS, at_depth(9.0), t * MS)
        assert len(a.commands) == t // 10  # waits for the cage
        odometry_first.cage(t * MS, cage, 0.0, t * MS)
        assert len(a.commands) == t // 10 + 1
        cage_first.cage(t * MS, cage, 0.0, t * MS)
        cage_first.odometry(t * MS, at_depth(9.0), t * MS)
    assert a.commands == b.commands  # arrival order does not matter
    # samples ahead of the odometry are kept (up to CAGE_QUEUE_LENGTH), older ones are dropped
    for k in range(CAGE_QUEUE_LENGTH + 5):
        cage_first.cage((200 + 10 * k) * MS, 10.0, 0.0, 200 * MS)
    n = len(b.commands)
    cage_first.odometry(200 * MS, at_depth(9.0), 210 * MS)  # its sample fell out of the queue
    assert len(b.commands) == n
    cage_first.odometry((200 + 10 * 10) * MS, at_depth(9.0), 220 * MS)
    assert len(b.commands) == n + 1


def test_fields_of_unmeasured_states_are_not_read():
    class Namespace:
        def __init__(self, **kw):
            self.__dict__.update(kw)

    message = Namespace(
        header=Namespace(frame_id="odom_ned"),
        child_frame_id="base_link_frd",
        pose=Namespace(
            pose=Namespace(
                position=Namespace(z=3.0),
                orientation=Namespace(x=math.nan, y=math.nan, z=math.nan, w=math.nan),
            )
        ),
        twist=Namespace(
            twist=Namespace(linear=Namespace(x=1.5, z=math.nan), angular=Namespace(y=0.1))
        ),
    )
    fields = fields_from_message(message, ("q", "z"))
    assert fields == OdometryFields(
        "odom_ned", "base_link_frd", 3.0, (0.0, 0.0, 0.0, 1.0), 1.5, 0.0, 0.1
    )


def test_capture_ready_after_the_hold_false_at_once_on_cage_loss_and_failsafe():
    """At the cage, still: true exactly ``capture_hold`` after the first step, published once on
    each change; false at the first step after reference_timeout without a cage sample, and at
    the failsafe's first tick."""
    g, out = guarded(capture_hold=1.0, reference_timeout=0.5, input_timeout=0.5)
    run(g, 10, 1000)  # steps at 10..990 ms: held 0.98 s at the last
    assert out.captures == [] and not g.capture.ready and g.capture.reason == "holding"
    assert g.capture.held == pytest.approx(0.98)
    run(g, 1000, 1020)
    assert out.captures == [True] and g.capture.ready  # at 1010 ms: held 1.0 s
    assert g.figures()["capture_ready"] is True
    run(g, 1020, 1511, cage=None)  # the last cage sample arrived at 1010 ms
    assert out.captures == [True]  # 1510 - 1010 = 500 ms: still fresh (age <= timeout)
    run(g, 1520, 1530, cage=None)
    assert out.captures == [True, False] and g.capture.reason == "cage estimate stale"
    run(g, 1530, 3000)  # the cage back: captured afresh, true again after a full hold
    assert out.captures == [True, False, True]
    g.watchdog(3600 * MS)  # last odometry at 2990 ms: 610 ms > input_timeout
    assert (
        out.captures == [True, False, True, False] and g.capture.reason == "failsafe: no odometry"
    )


def test_disengaged_it_answers_with_holds_and_engages_only_when_fresh_and_locked():
    g, out = guarded(engaged=False, input_timeout=0.5, reference_timeout=2.0)
    assert g.activation_refusal(0) == "no odometry received yet"
    run(g, 10, 510, cage=None)  # odometry only
    assert out.commands == [] and out.holds == [t * MS for t in range(10, 510, 10)]
    assert g.activation_refusal(500 * MS) == "no cage sample received yet"
    run(g, 510, 610)
    assert g.activation_refusal(600 * MS) is None
    # odometry older than input_timeout, then a cage older than reference_timeout
    assert g.activation_refusal(1101 * MS).startswith("odometry stale: the last one arrived 0.50")
    run(g, 610, 3000, cage=None)
    assert g.activation_refusal(3000 * MS).startswith("cage stale: the last sample arrived 2.40")
    g.watchdog(10_000 * MS)  # disengaged: no failsafe command either
    assert out.commands == []


def test_an_unlocked_predictor_refuses_and_engaging_starts_from_the_plane_held():
    settings = AutopilotSettings(mode="lq_servo", cage_estimator="predictor", capture_time=0.0)
    out = Recorder()
    config = GuardConfig(plane_limit=MODEL.plane_limit, plane_rate_limit=MODEL.plane_rate_limit)
    g = GuardedAutopilot(DepthAutopilot(MODEL, settings), config, out, engaged=False)
    for t in range(0, 1000, 200):  # sparse (5 Hz): the predictor needs a fitted model
        g.cage(t * MS, 10.0, 0.0, t * MS)
        g.odometry(t * MS, at_depth(8.0), t * MS)
    assert g.activation_refusal(800 * MS).startswith("cage estimate not locked yet (model")
    g, out = guarded(engaged=False)
    run(g, 0, 100, z=8.0)  # 2 m above the cage: the law wants the full plane
    g.engage(from_plane=0.0)
    run(g, 100, 200, z=8.0)
    step = MODEL.plane_rate_limit * 0.01
    assert abs(out.commands[0]) <= step + 1e-12  # bumpless from 0
    assert all(abs(b - a) <= step + 1e-12 for a, b in zip(out.commands, out.commands[1:]))


def test_disengaging_ramps_to_exactly_zero_within_the_rate_limit_then_is_silent():
    g, out = guarded()
    run(g, 0, 1000, z=8.0)  # engaged from the start (autostart)
    plane = g.last_command
    assert abs(plane) > 0.1
    assert g.disengage() == pytest.approx(abs(plane) / MODEL.plane_rate_limit)
    n = len(out.commands)
    run(g, 1000, 2000, z=8.0)
    ramp = out.commands[n - 1 :]
    step = MODEL.plane_rate_limit * 0.01
    assert len(ramp) - 1 == math.ceil(abs(plane) / step - 1e-9)  # closed form: |δ0| / (rate·dt)
    assert ramp[-1] == 0.0 and all(
        abs(abs(a - b) - step) < 1e-12 for a, b in zip(ramp[:-2], ramp[1:-1])
    )
    assert len(out.holds) == 100 - (len(ramp) - 1)  # then each step is answered by a hold
    assert ("info", "disengaged: plane command at 0.0 rad, no more commands") in out.logs


def test_odometry_stopping_mid_ramp_lets_the_watchdog_finish_it():
    g, out = guarded(input_timeout=0.5)
    run(g, 0, 1000, z=8.0)
    g.disengage()
    n = len(out.commands)
    run(g, 1000, 1030, z=8.0)  # three ramp steps, then no odometry
    left = abs(g.last_command)
    ticks = 0
    while g.disengaging:
        ticks += 1
        g.watchdog((1520 + 50 * ticks) * MS)
    assert ticks == math.ceil(left / (MODEL.plane_rate_limit * 0.05) - 1e-9)
    assert out.commands[-1] == 0.0
    g.watchdog(5000 * MS)
    assert out.commands[-1] == 0.0 and len(out.commands) == n + 3 + ticks
