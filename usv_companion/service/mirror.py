"""The autopilot's mission, mirrored onto the companion (sans-I/O: messages and time in,
messages out).

No autopilot mission may be lost or go stale here:

* Downloads (MISSION_REQUEST_LIST ...) start when the autopilot is first heard, when its
  MISSION_CURRENT shows another mission (its `mission_id` where the autopilot fills it, as
  PX4 does; otherwise a `total` other than the mirrored mission's, read as the profile
  says: ArduPilot's leaves home out), when it enters a mission mode (AUTO), on
  MAV_CMD_MISSION_START,
  and before every engagement (`verify`, unless one just completed), unless a fresh non-zero
  MISSION_CURRENT.mission_id equal to the mirrored mission's vouches for it (ArduPilot sends
  0 there, so a same-length edit is only visible by downloading again). A verification that
  gets a MISSION_COUNT with the mirrored mission's non-zero opaque id stops there. A failed
  download is retried every MIRROR_RETRY_S.
* While a session flies the autopilot's mission (`poll(watching=True)`) and no mission id
  vouches for it, a read starts every `verify_period_s`, or less often if that would take
  more than `verify_budget_bytes_s` of link on average (the bytes of the last read, both
  ways, over the budget: the time from its start to the next). ArduPilot offers nothing
  cheaper that shows a same-count edit (no mission id; an opaque id only in builds with
  AP_MAVLINK_MISSION_OPAQUE_ID_ENABLED, which end the read at MISSION_COUNT; MISSION_CURRENT
  has seq, total, state and mode only), and it refuses reads while a ground station
  uploads (MAV_MISSION_DENIED, MissionItemProtocol.cpp), so a read is never half old, half
  new. That refusal is also the cheap signal: between reads, every `upload_probe_period_s`,
  a lone MISSION_REQUEST_LIST (about 40 bytes with its answer) asks for the count; a
  DENIED answer means a ground station is uploading, and the mission is read as soon as a
  probe is answered with a MISSION_COUNT again (the upload over), whatever its count, so an
  edit is mirrored a probe period after its upload ends instead of up to a read period.
  ArduPilot keeps no state for a list request (it serves item requests as they come).
* Missions are compared as the profile's `mission_content` gives them (no `current` flags;
  ArduPilot: home's position left out, it moves with the position estimate until arming).
* A downloaded mission that cannot be built for a reason that can go away (no local origin
  yet for global-frame waypoints, no state yet) is kept pending and offered again by
  `retry()` as soon as the owner has what was missing. The local origin is asked for at once
  (MAV_CMD_REQUEST_MESSAGE GPS_GLOBAL_ORIGIN), again every `origin_request_period_s` until
  it arrives: ArduPilot sends it only when its EKF origin is set and on request.
* `why_no_mission()` says why there is no mission to fly; events to show and log are queued
  for the owner (`pop_notes`).

The owner (`CompanionCore`) installs what `pop_update()` gives: a new mission, or () when the
autopilot's mission was cleared.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.config.companion import MissionSettings
from usv_companion.mavlink.mission_items import MissionItem
from usv_companion.mavlink.mission_protocol import NO_MISSION_TOTAL, MissionClient
from usv_companion.mavlink.plan_ids import NO_PLAN_ID, plan_id

Message = mavlink.MAVLink_message
Items = tuple[MissionItem, ...]
MIRROR_RETRY_S = 2.0
"""A failed or outdated download is retried at most this often."""
CURRENT_FRESH_S = 3.0
"""A MISSION_CURRENT (streamed at ~1 Hz) older than this no longer vouches for the mirror."""
VERIFIED_FRESH_S = 5.0
"""A download that completed this recently counts as the verification of an engagement."""
FRAME_OVERHEAD_BYTES = 12
"""MAVLink 2 header (10) and checksum (2) of an unsigned frame."""
NO_MISSION = "no mission"
WAIT_ORIGIN = "the local origin"
WAIT_STATE = "the boat's position"


@dataclass(frozen=True)
class Verdict:
    """The owner's answer to "can this mission be flown?": `waiting_for` names a missing
    input that will come (the mission stays pending), `rejection` a final refusal, `empty`
    a mission with nothing to fly (no items, or only ArduPilot's home in seq 0)."""

    waiting_for: str = ""
    rejection: str = ""
    empty: bool = False


Check = Callable[[Items], Verdict]


def content(items: Items) -> Items:
    """A mission without its `current` flags, which move as it is flown (MISSION_SET_CURRENT)
    and are no change of the mission."""
    return tuple(replace(it, current=0) for it in items)


class MissionRules(Protocol):
    """What the autopilot's profile says about its mission (`autopilots/base.py`)."""

    def mission_current_total(self, items: int) -> int: ...

    def mission_content(self, items: Sequence[MissionItem]) -> Items: ...


def frame_bytes(msg: Message) -> int:
    """Bytes of `msg` on the link (MAVLink 2, full payload: an upper bound)."""
    return FRAME_OVERHEAD_BYTES + type(msg).unpacker.size


class MissionMirror:
    """Downloads the autopilot's mission and hands changes to the owner."""

    def __init__(self, own: tuple[int, int], autopilot: tuple[int, int],
                 settings: MissionSettings, check: Check, enabled: bool,
                 rules: Callable[[], MissionRules | None] = lambda: None) -> None:
        self.own = own
        self.rules = rules  # the autopilot's profile, once known
        self.autopilot = autopilot
        self.m = settings
        self.check = check
        self.enabled = enabled
        self.client: MissionClient | None = None
        self.last: Items | None = None  # the autopilot's mission as last downloaded
        self.last_id = NO_PLAN_ID  # its id (MISSION_COUNT.opaque_id or MISSION_CURRENT's)
        self.total_seen: int | None = None  # items in the last download
        self.autopilot_id = NO_PLAN_ID  # latest non-zero MISSION_CURRENT.mission_id
        self.current_rx = -math.inf  # when MISSION_CURRENT last arrived
        self.pending: Items | None = None  # downloaded, waiting for `waiting_for`
        self.waiting_for = ""
        self.rejected = ""  # why the latest autopilot mission was refused
        self.failed = ""  # why the latest download failed
        self.retry_at = -math.inf
        self.verified_at = -math.inf  # when a download last completed
        self.origin_known = False
        self.found = False
        self.last_origin_request = -math.inf
        self._id_at_start = NO_PLAN_ID  # MISSION_CURRENT's id when the download started
        self.read_bytes = 0  # bytes of the download under way (or the last one), both ways
        self.read_started = -math.inf  # when it started
        self.watch_pause_s = settings.verify_period_s  # from its start to the next watching read
        self.probe_sent_at = -math.inf  # the last upload probe (a lone MISSION_REQUEST_LIST)
        self.probing = False  # its answer is awaited
        self.upload_seen = False  # a probe was refused: a ground station is uploading
        self._update: Items | None = None
        self._notes: list[tuple[int, str]] = []

    # ------------------------------------------------------------------ owner API
    @property
    def busy(self) -> bool:
        return self.client is not None and self.client.busy

    def pop_update(self) -> Items | None:
        """A mission to install (from the autopilot); () if the autopilot's mission was
        cleared, or replaced by one that cannot be flown (yet): the old one must not be
        flown any more; None if nothing changed."""
        u, self._update = self._update, None
        return u

    def pop_notes(self) -> list[tuple[int, str]]:
        """(MAV_SEVERITY, text) events since the last call, for STATUSTEXT and the log."""
        n, self._notes = self._notes, []
        return n

    def why_no_mission(self) -> str:
        if self.pending is not None:
            return f"{NO_MISSION}: waiting for {self.waiting_for} to build the autopilot's mission"
        if self.rejected:
            return f"{NO_MISSION}: autopilot mission rejected: {self.rejected}"
        if self.failed:  # before `busy`: retries do not make the status flap
            return f"{NO_MISSION}: {self.failed}"
        if self.busy:
            return f"{NO_MISSION}: downloading the autopilot's mission"
        return NO_MISSION

    def autopilot_found(self, now: float) -> list[Message]:
        self.found = True
        return self._download(now) + self.poll(now)

    def mode_changed(self, mission_mode: bool, now: float) -> list[Message]:
        """The autopilot changed mode; `mission_mode`: into one that flies its mission."""
        return self._download(now) if mission_mode else []

    def mission_start(self, now: float) -> list[Message]:
        return self._download(now)

    def origin_arrived(self) -> None:
        self.origin_known = True
        self.retry()

    def assume(self, items: Items) -> None:
        """The owner flies `items` (a restarted session's, kept in its state folder) until
        a download says otherwise: a download of the same mission is no change."""
        self.last, self.total_seen = items, len(items)

    def superseded(self) -> None:
        """A newer mission (uploaded to the companion) replaced the autopilot's: a pending
        one is not offered any more (the latest upload wins)."""
        self.pending, self.waiting_for = None, ""

    def retry(self) -> None:
        """Offer the pending mission again (the owner now has what it waited for)."""
        if self.pending is not None:
            items, self.pending = self.pending, None
            self._evaluate(items)

    @property
    def first_download_due(self) -> bool:
        """No download has completed yet, and none has failed: one is under way or due."""
        return self.enabled and self.last is None and not self.failed

    def needs_verification(self, now: float) -> bool:
        """True unless a download just confirmed the mirror or MISSION_CURRENT vouches."""
        if not self.enabled or now - self.verified_at <= VERIFIED_FRESH_S:
            return False
        vouched = (self.autopilot_id != NO_PLAN_ID and self.autopilot_id == self.last_id
                   and now - self.current_rx <= CURRENT_FRESH_S)
        return not vouched

    def verify(self, now: float) -> list[Message]:
        """Start the verifying download (idempotent while one runs; after a failure, not
        before MIRROR_RETRY_S: an autopilot busy with an upload answers DENIED at once)."""
        if self.failed and now < self.retry_at:
            return []
        return self._download(now, known_id=self.last_id)

    def on_mission_current(self, msg: Message, now: float) -> list[Message]:
        if not self.found:
            return []  # the first HEARTBEAT (who the autopilot is) starts the first download
        total = int(getattr(msg, "total", 0))
        total = 0 if total == NO_MISSION_TOTAL else total
        mid = plan_id(msg)
        self.current_rx = now
        if mid != NO_PLAN_ID:
            self.autopilot_id = mid
            changed = mid != self.last_id
        else:
            changed = self.total_seen is None or total != self._total_of(self.total_seen)
        if changed and now >= self.retry_at:
            return self._download(now)
        return []

    def handle(self, msg: Message, now: float) -> list[Message]:
        """A MISSION_* reply from the autopilot to us."""
        if self.client is None:
            return self._probe_answer(msg, now)
        self.read_bytes += frame_bytes(msg)
        out = self._count(self.client.handle(msg, now))
        self._check_done(now)
        return out

    def poll(self, now: float, watching: bool = False) -> list[Message]:
        """Timeouts and retries; `watching`: a session flies the autopilot's mission, which
        is read again as the module docstring says."""
        out: list[Message] = []
        if self.client is not None:
            out += self._count(self.client.poll(now))
            self._check_done(now)
        if self.probing and now - self.probe_sent_at > self.m.mirror_timeout_s:
            self.probing = False  # unanswered, as a download's request would time out
        if watching and self._watch_due(now):  # an opaque id ends it at MISSION_COUNT
            out += self._download(now, known_id=self.last_id)
        elif watching and self._probe_due(now):
            self.probe_sent_at, self.probing = now, True
            out.append(mavlink.MAVLink_mission_request_list_message(
                *self.autopilot, mavlink.MAV_MISSION_TYPE_MISSION))
        if self.enabled and self.failed and not self.busy and now >= self.retry_at:
            out += self._download(now)
        if self.found and not self.origin_known:
            if now - self.last_origin_request >= self.m.origin_request_period_s:
                self.last_origin_request = now
                out.append(mavlink.MAVLink_command_long_message(
                    *self.autopilot, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                    float(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN), 0, 0, 0, 0, 0, 0))
        return out

    # ------------------------------------------------------------------ internals
    def _total_of(self, items: int) -> int:
        r = self.rules()
        return items if r is None else r.mission_current_total(items)

    def _content(self, items: Items) -> Items:
        r = self.rules()
        return content(items) if r is None else r.mission_content(items)

    def _watch_due(self, now: float) -> bool:
        """A watching read is due: none under way, the last one (or a failure's retry) long
        enough ago, and no fresh mission id vouching for the mirror."""
        if not self.enabled or self.busy or self.last is None or now < self.retry_at:
            return False
        vouched = (self.autopilot_id != NO_PLAN_ID and self.autopilot_id == self.last_id
                   and now - self.current_rx <= CURRENT_FRESH_S)
        return not vouched and now - self.read_started >= self.watch_pause_s

    def _probe_due(self, now: float) -> bool:
        """Only where the mission has no id: with one, a watching read ends at its
        MISSION_COUNT and costs what a probe does."""
        p = self.m.upload_probe_period_s
        return (p > 0.0 and self.enabled and not self.busy and self.last is not None
                and self.last_id == NO_PLAN_ID and now - self.probe_sent_at >= p)

    def _probe_answer(self, msg: Message, now: float) -> list[Message]:
        """The answer to an upload probe: DENIED (an upload under way) or MISSION_COUNT."""
        if not self.probing:
            return []
        kind = msg.get_type()
        if int(getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION)) != \
                mavlink.MAV_MISSION_TYPE_MISSION:
            return []
        if kind == "MISSION_ACK":
            self.probing = False
            if int(msg.type) == mavlink.MAV_MISSION_DENIED:
                self.upload_seen = True
            return []
        if kind != "MISSION_COUNT":
            return []
        self.probing = False
        if self.upload_seen or int(msg.count) != self.total_seen:
            self.upload_seen = False
            return self._download(now, known_id=self.last_id)
        return []

    def _count(self, msgs: list[Message]) -> list[Message]:
        self.read_bytes += sum(frame_bytes(m) for m in msgs)
        return msgs

    def _download(self, now: float, known_id: int = NO_PLAN_ID) -> list[Message]:
        if not self.enabled or self.busy:
            return []
        self.retry_at = now + MIRROR_RETRY_S
        self.client = MissionClient(
            *self.own, *self.autopilot, timeout_s=self.m.mirror_timeout_s,
            max_retries=self.m.protocol_retries,
        )
        self._id_at_start = self.autopilot_id
        self.read_bytes, self.read_started = 0, now
        return self._count(self.client.start_download(now, known_id=known_id))

    def _check_done(self, now: float) -> None:
        c = self.client
        if c is None or not c.done:
            return
        self.client = None
        if c.result != mavlink.MAV_MISSION_ACCEPTED:
            failed = f"mission download failed: {c.error}"
            if failed != self.failed:  # retried quietly until it works or fails otherwise
                self._notes.append((mavlink.MAV_SEVERITY_WARNING, failed))
            self.failed = failed
            self.retry_at = now + MIRROR_RETRY_S
            return
        self.failed = ""
        self.verified_at = now
        self.watch_pause_s = max(self.m.verify_period_s,
                                 self.read_bytes / self.m.verify_budget_bytes_s)
        if c.unchanged:
            return
        items = self._content(tuple(c.items))
        self.total_seen = len(items)
        self.last_id = c.mission_id or self._id_at_start
        if items == self.last:
            return
        self.last = items
        self.pending, self.waiting_for, self.rejected = None, "", ""
        self._evaluate(items)

    def _evaluate(self, items: Items) -> None:
        v = self.check(items)
        if v.empty:
            self._update = ()  # cleared: the mission it replaced is no longer the autopilot's
        elif v.waiting_for:
            self.pending, self.waiting_for = items, v.waiting_for
            self._update = ()  # the mission it replaced is out of date
            self._notes.append((mavlink.MAV_SEVERITY_NOTICE,
                                f"autopilot mission waits for {v.waiting_for}"))
        elif v.rejection:
            self.rejected = v.rejection
            self._update = ()
            self._notes.append((mavlink.MAV_SEVERITY_WARNING,
                                f"autopilot mission rejected: {v.rejection}"))
        else:
            self.pending, self.waiting_for, self.rejected = None, "", ""
            self._update = items
