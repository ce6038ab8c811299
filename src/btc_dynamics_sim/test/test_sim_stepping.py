"""sim_node's command hold, command checks and lockstep hand-shake (sim_stepping.SimStepping), without DDS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from btc_dynamics_sim.sim_stepping import STATUS_PERIOD_S, SimStepping, impulse_request, speed_rgba

OMEGA_MAX = 1000.0
HOVER = np.full(4, 500.0)
CMD = np.array([510.0, 490.0, 505.0, 495.0])


def ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def lockstep(**kw) -> SimStepping:
    s = SimStepping(HOVER, OMEGA_MAX, command_timeout_s=0.2, lockstep=True, lockstep_start_delay_s=0.5, **kw)
    assert s.start_due(True, 10.0) is False and s.start_due(True, 10.5) is True
    return s


def test_a_valid_command_answering_the_state_advances_the_plant_once():
    s = lockstep()
    assert s.on_command(CMD, ns(0.0), 0.0) == (None, True) and s.answered
    np.testing.assert_array_equal(s.command, CMD)
    assert s.on_command(CMD + 1, ns(0.0), 0.0) == (None, False)  # the same stamp again: answered already
    np.testing.assert_array_equal(s.command, CMD)  # a duplicate is not taken either
    s.answered = False  # the plant advanced to 0.01
    assert s.on_command(CMD, ns(0.005), 0.01) == (None, False)  # valid, but it answers no state
    assert s.on_command(CMD, ns(0.01), 0.01) == (None, True)
    assert s.rejected == 0 and s.last_valid_cmd_time_s == 0.01


@pytest.mark.parametrize("bad, why", [(np.array([math.nan, 500.0, 500.0, 500.0]), "non-finite rotor speed"),
                                      (np.array([5000.0, 500.0, 500.0, 500.0]), "beyond omega_max"),
                                      (np.array([500.0, 500.0]), "expected 4 rotor speeds")])
def test_an_invalid_command_still_answers_the_state_and_the_last_valid_one_is_held(bad, why):
    s = lockstep()
    s.on_command(CMD, ns(0.0), 0.0)
    s.answered = False
    reason, advance = s.on_command(bad, ns(0.01), 0.01)
    assert why in reason and advance and s.rejected == 1
    np.testing.assert_array_equal(s.held_command(0.01)[0], CMD)


def test_stamps_ahead_of_the_plant_clock_or_out_of_order_are_rejected_and_never_lock_the_input():
    s = SimStepping(HOVER, OMEGA_MAX, command_timeout_s=0.2, lockstep=False)
    assert s.on_command(CMD, ns(1.0), 1.0) == (None, False)  # real time: never advances on a command
    reason, _ = s.on_command(CMD + 1, ns(11.0), 1.0)
    assert "ahead of the node clock" in reason
    reason, _ = s.on_command(CMD + 2, ns(0.99), 1.01)
    assert "out of order" in reason and s.rejected == 2
    np.testing.assert_array_equal(s.command, CMD)
    assert s.on_command(CMD + 3, ns(1.01), 1.01) == (None, False)  # the future stamp did not lock it
    np.testing.assert_array_equal(s.command, CMD + 3)


def test_no_valid_command_for_the_timeout_zeroes_the_rotors_and_says_so_once():
    s = SimStepping(HOVER, OMEGA_MAX, command_timeout_s=0.2, lockstep=False)
    np.testing.assert_array_equal(s.held_command(0.2)[0], HOVER)  # the initial command, up to the timeout
    cmd, note = s.held_command(0.21)
    assert not cmd.any() and note == "no valid motor command for 0.20 s: rotors to zero"
    assert s.held_command(0.22)[1] is None  # said once
    s.on_command(CMD, ns(0.23), 0.23)
    cmd, note = s.held_command(0.24)
    np.testing.assert_array_equal(cmd, CMD)
    assert note is None and not s.timed_out
    assert s.held_command(0.44)[1] is not None  # a new time-out is reported again


def test_the_lockstep_start_waits_for_listeners_then_the_settling_delay():
    s = SimStepping(HOVER, OMEGA_MAX, command_timeout_s=0.2, lockstep=True, lockstep_start_delay_s=0.5)
    assert not s.republish_due()
    assert s.on_command(CMD, ns(0.0), 0.0) == (None, False)  # before the start: nothing to answer
    assert not s.start_due(False, 1.0)
    assert not s.start_due(True, 2.0) and not s.start_due(True, 2.49)  # listeners seen at 2.0 s of wall time
    assert s.start_due(True, 2.5) and s.started
    assert not s.start_due(True, 3.0)  # started once
    assert s.republish_due()  # the first state is out and unanswered
    s.on_command(CMD, ns(0.0), 0.0)
    assert not s.republish_due()


def test_sim_status_goes_out_on_an_event_change_or_once_a_period():
    s = SimStepping(HOVER, OMEGA_MAX, command_timeout_s=0.2, lockstep=False)
    quiet, crashed = (False, False, False), (True, False, True)
    assert s.status_due(quiet, 0.0)
    assert not s.status_due(quiet, 0.01) and not s.status_due(quiet, STATUS_PERIOD_S - 0.01)
    assert s.status_due(quiet, STATUS_PERIOD_S)
    assert s.status_due(crashed, STATUS_PERIOD_S + 0.01)


def test_impulse_requests():
    imp, text = impulse_request((0.0, 0.0, 10.0), (0.1, 0.0, 0.0), 0.1, 0.0, 2.5)
    assert imp.start_s == 2.5 and imp.force_world_n == (0.0, 0.0, 10.0) and imp.duration_s == 0.1
    assert text == "impulse [0.0, 0.0, 10.0] N at [0.1, 0.0, 0.0] m for 0.100 s from t = 2.500 s"
    assert impulse_request((0, 0, 10), (0.1, 0, 0), 0.1, 1.0, 2.5)[0].start_s == 2.5  # in the past: now
    assert impulse_request((0, 0, 10), (0.1, 0, 0), 0.1, 3.0, 2.5)[0].start_s == 3.0
    for args, why in [(((0, 0, 10), (0.1, 0, 0), -1.0), "duration"), (((0, 0, math.nan), (0, 0, 0), 0.1), "non-finite"),
                      (((0, 0, 10), (2.0, 0, 0), 0.1), "off the airframe"), (((0, 0, 1e4), (0, 0, 0), 0.1), "beyond")]:
        imp, reason = impulse_request(*args, 0.0, 1.0)
        assert imp is None and why in reason, (args, reason)


def test_rotor_colours():
    assert speed_rgba(0.0) == (1.0, 1.0, 1.0, 1.0)
    assert speed_rgba(1.0) == (1.0, 0.0, 0.0, 1.0) == speed_rgba(3.0)
    assert speed_rgba(-0.5) == (0.5, 0.5, 1.0, 1.0)
