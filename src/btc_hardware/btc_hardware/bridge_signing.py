"""MAVLink 2 signing on the bridge's link (no rclpy): the key, the persisted timestamps, the rejected messages.

:class:`BridgeSigning` reads the key (``signing.key_file``) and the persisted signing state
(``signing.state_file``; empty: the key file's path + '.state'), installs both on the pymavlink connection
with mavlink_signing's :class:`~btc_hardware.mavlink_signing.SignatureCheck` in place of pymavlink's
``check_signature``, and writes the state at once. Every rejected incoming message (unsigned, wrongly signed,
replayed, too old) is counted and logged. The owner saves the state periodically
(:meth:`~BridgeSigning.save_if_changed`) and at shutdown (:meth:`~BridgeSigning.close`), so a recording
replayed after a restart is still a replay.
"""

from __future__ import annotations

import os
import time

from btc_common.params_io import ParameterError

from .mavlink_link import LOG_THROTTLE_S, MavlinkLink
from .mavlink_signing import (
    SignatureCheck,
    SigningState,
    default_state_file,
    load_signing_key,
    load_signing_state,
    save_signing_state,
)
from .params import SigningParams


class BridgeSigning:
    """Signing of ``link``'s connection with ``sp`` (raises ParameterError for a bad key or state file)."""

    def __init__(self, link: MavlinkLink, sp: SigningParams):
        self.log = link.log
        self.mav = link.mav
        self.rejected = 0
        key = load_signing_key(sp.key_file)
        if os.stat(sp.key_file).st_mode & 0o077:
            self.log.warning("signing key file is readable by group/others: chmod 600 it")
        self.state_file = sp.state_file or default_state_file(sp.key_file)
        state = load_signing_state(self.state_file)
        if state is None:
            self.log.warning(
                f"no signing state at {self.state_file}: first start (or the file was removed); replay "
                "protection across restarts begins now")
            state = SigningState()
        t_unix = time.time()
        # Unsigned and badly signed messages both reach this callback; returning False rejects them.
        link.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=self._reject_unsigned,
                                link_id=sp.link_id, initial_timestamp=state.start_timestamp(t_unix))
        self.mav.signing.stream_timestamps = dict(state.streams)
        self.check = SignatureCheck(self.mav.signing)
        self.mav.check_signature = self.check  # the spec's rules, signature first (mavlink_signing)
        try:
            self.save()  # at once: an unwritable path is an error now, not after a flight
        except OSError as exc:
            raise ParameterError("signing.state_file", f"cannot write the signing state {self.state_file}: "
                                                       f"{exc}") from exc
        self.log.info(f"signing state {self.state_file}: {len(state.streams)} known stream(s)")

    def _reject_unsigned(self, _mav, msg_id: int) -> bool:
        self.rejected += 1
        check = self.check  # set before any message can arrive
        why = check.last_reason or "unsigned"  # pymavlink calls the check for signed messages only
        check.last_reason = ""
        self.log.warning(f"rejected MAVLink message id {msg_id}: {why} ({self.rejected} "
                         f"rejected: {check.bad_signatures} wrong signature, {check.replays} replayed, "
                         f"{check.too_old} too old)", throttle_duration_sec=LOG_THROTTLE_S)
        return False

    def save(self):
        """Write the signing state now (OSError if it cannot be written)."""
        s = self.mav.signing
        save_signing_state(self.state_file, SigningState(int(s.timestamp), dict(s.stream_timestamps)))
        self.check.changed = False

    def save_if_changed(self):
        """Periodically: write the state if a stream moved since the last write (errors logged, throttled)."""
        if self.check.changed:
            try:
                self.save()
            except OSError as exc:
                self.log.error(f"cannot write the signing state {self.state_file}: {exc}",
                               throttle_duration_sec=10.0)

    def close(self):
        """At shutdown, after the last signed message: the state covers everything sent and accepted."""
        try:
            self.save()
        except OSError as exc:
            self.log.error(f"cannot write the signing state {self.state_file}: {exc}")
