"""MAVLink 2 signing: the key file, signature rules, persisted timestamps across a restart, the UDP peer."""

from __future__ import annotations

import os
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from btc_common.params_io import ParameterError
from btc_hardware.mavlink_signing import (
    NEW_STREAM_WINDOW,
    SignatureCheck,
    SigningState,
    UdpPeer,
    load_signing_key,
    load_signing_state,
    save_signing_state,
    timestamp_from_unix,
)


def test_signing_key_file(tmp_path):
    key = bytes(range(32))
    raw = tmp_path / "raw.key"
    raw.write_bytes(key)
    assert load_signing_key(raw) == key
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(key.hex() + "\n")
    assert load_signing_key(hexfile) == key
    short = tmp_path / "short.key"
    short.write_bytes(key[:31])
    with pytest.raises(ParameterError, match="signing.key_file"):
        load_signing_key(short)
    # The key pasted into the parameter is a missing path; the error never repeats it.
    with pytest.raises(ParameterError) as info:
        load_signing_key(key.hex())
    assert key.hex() not in str(info.value) and "path" in str(info.value)


# --- MAVLink 2 signing: signature rules, persisted timestamps, UDP peer ------------------------------------------

KEY, WRONG_KEY = bytes(range(1, 33)), bytes(range(101, 133))
# The tests' local clock is pinned at import (T0_UNIX): the rules are relative to it, and a full suite runs
# minutes after collection (a receiver on the live clock would see T0 streams as over a minute old).
T0_UNIX = time.time()
T0 = timestamp_from_unix(T0_UNIX)


def sender(key=KEY, link_id=1, timestamp=T0, sysid=1, compid=1) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return mav


def heartbeat(mav: mavlink2.MAVLink) -> bytes:
    return mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)  # signed with the sender's next timestamp


def receiver(state: SigningState | None = None, stock: bool = False, t_unix: float | None = None):
    """A receiving parser with the bridge's set-up (``stock``: pymavlink's own check_signature instead)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.robust_parsing = True
    state = state or SigningState()
    mav.signing.secret_key = KEY
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    mav.signing.timestamp = state.start_timestamp(time.time() if t_unix is None else t_unix)
    mav.signing.stream_timestamps = dict(state.streams)
    check = None
    if not stock:
        check = SignatureCheck(mav.signing)
        mav.check_signature = check
    return mav, check


def accepted(mav: mavlink2.MAVLink, buf: bytes) -> bool:
    msgs = mav.parse_buffer(buf)
    assert msgs is not None and len(msgs) == 1
    return msgs[0].get_type() == "HEARTBEAT"


def test_signature_rules_genuine_replay_wrong_key_new_stream():
    rx, check = receiver(t_unix=T0_UNIX)
    vehicle = sender()
    first = heartbeat(vehicle)
    assert accepted(rx, first) and check.changed
    assert not accepted(rx, first) and "replay" in check.last_reason  # the same bytes again
    assert accepted(rx, heartbeat(vehicle))  # newer: accepted
    assert not accepted(rx, heartbeat(sender(key=WRONG_KEY, timestamp=T0 + 10**6)))
    assert check.last_reason == "wrong signature" and check.bad_signatures == 1
    # A stream never seen: at most one minute behind the local timestamp.
    assert not accepted(rx, heartbeat(sender(link_id=2, timestamp=T0 - NEW_STREAM_WINDOW - 10)))
    assert "more than one minute" in check.last_reason
    assert accepted(rx, heartbeat(sender(link_id=3, timestamp=T0 - NEW_STREAM_WINDOW // 2)))
    assert set(rx.signing.stream_timestamps) == {(1, 1, 1), (3, 1, 1)}


def test_a_forgery_with_a_future_timestamp_does_not_lock_out_the_genuine_stream():
    forged = heartbeat(sender(key=WRONG_KEY, timestamp=T0 + 100 * 10**5))  # 100 s ahead, same stream
    for stock in (True, False):
        rx, _ = receiver(stock=stock, t_unix=T0_UNIX)
        vehicle = sender()
        assert accepted(rx, heartbeat(vehicle))
        assert not accepted(rx, forged)
        # pymavlink 2.4.50's own check stored the forged timestamp before comparing the signature.
        assert accepted(rx, heartbeat(vehicle)) is (not stock)


def test_replays_across_a_restart_are_rejected_with_the_persisted_state(tmp_path):
    """Signed traffic recorded 13.6 s ago, replayed to a restarted receiver."""
    t_record = time.time() - 13.6
    vehicle = sender(timestamp=timestamp_from_unix(t_record))
    recording = [heartbeat(vehicle) for _ in range(5)]
    rx, _ = receiver(t_unix=t_record)
    assert all(accepted(rx, b) for b in recording)
    path = tmp_path / "link.key.state"
    save_signing_state(path, SigningState(rx.signing.timestamp, dict(rx.signing.stream_timestamps)))
    assert path.stat().st_mode & 0o777 == 0o600 and os.listdir(tmp_path) == ["link.key.state"]
    # Without the state (the old behaviour): a new stream inside the one-minute window, every replay accepted.
    fresh, _ = receiver()
    assert all(accepted(fresh, b) for b in recording)
    # With it: every replayed message rejected; the vehicle's next message accepted.
    restarted, check = receiver(load_signing_state(path))
    assert not any(accepted(restarted, b) for b in recording) and check.replays == len(recording)
    assert accepted(restarted, heartbeat(vehicle))


def test_signing_state_file_round_trip_missing_and_corrupt(tmp_path):
    path = tmp_path / "state"
    assert load_signing_state(path) is None  # first start
    state = SigningState(T0 + 5, {(1, 1, 1): T0 + 3, (2, 1, 191): T0 - 7})
    save_signing_state(path, state)
    assert load_signing_state(path) == state
    # Start-up: the larger of the system clock and the stored timestamp, never one already used.
    assert state.start_timestamp(0.0) == T0 + 6
    assert state.start_timestamp(time.time() + 100.0) >= T0 + 100 * 10**5
    good = path.read_text()
    corrupt = {
        "truncated": good[: len(good) // 2],
        "not json": "timestamp=5",
        "other format": '{"format": "x", "version": 1, "timestamp": 1, "streams": []}',
        "newer version": good.replace('"version": 1', '"version": 2'),
        "negative": good.replace(f'"timestamp": {T0 + 5}', '"timestamp": -5'),
        "over 48 bit": good.replace(f'"timestamp": {T0 + 5}', f'"timestamp": {1 << 48}'),
        "float": good.replace(f'"timestamp": {T0 + 5}', '"timestamp": 5.5'),
        "bad id": good.replace('"system": 1,', '"system": 256,', 1),
    }
    for what, text in corrupt.items():
        path.write_text(text)
        with pytest.raises(ParameterError, match="signing.state_file") as info:
            load_signing_state(path)
        assert str(path) in str(info.value), what
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(ParameterError, match="signing.state_file"):
        load_signing_state(path)


def test_udp_peer_rules():
    a, b = ("127.0.0.1", 1000), ("127.0.0.1", 2000)
    peer = UdpPeer(timeout_s=2.5)
    assert peer.address is None and peer.admits(a, 0.0) and peer.admits(b, 0.0)  # free: anyone may claim it
    assert peer.on_vehicle_heartbeat(a, 0.0) and peer.address == a
    assert not peer.admits(b, 1.0) and not peer.on_vehicle_heartbeat(b, 1.0)  # a is live: b is not heard
    assert peer.on_vehicle_heartbeat(a, 2.0)
    assert not peer.admits(b, 4.5) and peer.admits(b, 4.51)  # a silent for longer than the link timeout
    assert peer.on_vehicle_heartbeat(b, 4.51) and peer.address == b and not peer.admits(a, 5.0)
    pinned = UdpPeer(timeout_s=2.5, fixed=a)  # udpout destination, or udp_peer set
    assert pinned.admits(a, 0.0) and not pinned.admits(b, 100.0) and not pinned.on_vehicle_heartbeat(b, 100.0)
    assert pinned.address == a
