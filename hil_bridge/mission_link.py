"""The bridge's side of the mission protocol: fly the mission the vehicle holds (issue 19 item 4).

``ptnsmc bridge --mission vehicle`` downloads the vehicle's mission with the standard
MAVLink mission protocol, maps it to a :class:`controller.mission.Mission` (the controller
FMU's ``mission_*`` / ``leg_*`` parameters), flies it, reports each leg's verdict, and
re-reads the mission when the vehicle says it changed. Docs: docs/missions.md ("From the
autopilot") and docs/bridge.md.

**Download** (:class:`MissionDownload`, non-blocking, driven by the link's messages and
:meth:`MissionDownload.tick`): MISSION_REQUEST_LIST -> MISSION_COUNT, then one
MISSION_REQUEST_INT per item -> MISSION_ITEM_INT, then MISSION_ACK ACCEPTED to end the
transfer. A request unanswered for ``retry`` s is sent again, up to ``retries`` times;
then :class:`MissionLinkError` names what did not come. A MISSION_ACK with an error
(the vehicle refused, e.g. DENIED while someone uploads) and a MISSION_COUNT that
disagrees with the first one during the download ("inconsistent counts": the mission
changed under the download) are errors too.

**Mapping** (:func:`to_mission`), ArduPilot's conventions: item 0 is home (its absolute
altitude is the reference of MAV_FRAME_GLOBAL_RELATIVE_ALT items); each NAV item is a leg:

* MAV_CMD_NAV_WAYPOINT (16): the leg's end. Frames MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)
  (altitude above home; a depth is a negative altitude), MAV_FRAME_GLOBAL(_INT) (above mean
  sea level), MAV_FRAME_LOCAL_NED (x, y in m x 1e4 as MISSION_ITEM_INT carries them, z
  down; ArduPilot refuses local frames, other autopilots take them). The position becomes
  north/east/down in the frame of LOCAL_POSITION_NED (the EKF origin; GPS_GLOBAL_ORIGIN).
  param1 = hold (s) at the end, param2 = acceptance radius (m; 0 = the default: ArduSub and
  ArduRover do not store it, so over them use the window item's param4). param3 (pass-by)
  and param4 (yaw) are not used: ArduSub does not store them and reads back 0, which
  cannot be told from "north". Leg 1 goes straight from where the vehicle is when the
  mission starts (``waypoint``), every later leg along the line from the previous
  waypoint (``line``), as ArduPilot's waypoint navigation flies it;
* MAV_CMD_NAV_LOITER_TIME (19): a waypoint with hold = param1;
* **arrival window** -- MAV_CMD_DO_SEND_SCRIPT_MESSAGE (217), param1 = :data:`WINDOW_ABSOLUTE`
  (19001: seconds of mission time, counted from the bridge's first control period) or
  :data:`WINDOW_PREVIOUS` (19002: seconds after the previous leg ended), param2 = earliest
  arrival, param3 = latest (0: no deadline), param4 = acceptance radius (m, 0: default).
  It applies to the next NAV item (DO items before a NAV item run on the way to it in
  ArduPilot). Why this item: a stock ground station writes any command with its four
  parameters (MAVProxy ``wp load`` of a QGC WPL 110 file, Mission Planner, QGC's raw
  editor); ArduPilot stores exactly this one with its id and three floats intact (a
  NAV_WAYPOINT loses param2..4, a CONDITION_DELAY keeps one value) and, flying AUTO
  itself, hands it to a Lua script if any -- it does nothing to the vehicle;
* MAV_CMD_DO_CHANGE_SPEED (178): param2 > 0 = the speed limit (m/s) from the next leg on,
  -2 back to the default, -1 no change (MAVLink's meanings);
* DO_SEND_SCRIPT_MESSAGE with another id: a message for the vehicle's own Lua scripts,
  skipped and said so (log, STATUSTEXT), never dropped silently;
* anything else: :class:`MissionLinkError` naming the item and the command (an item the
  bridge cannot fly is not skipped). So are a window item with no NAV item after it,
  two windows for one leg, a window that closes before it opens, a terrain frame, and
  whatever :meth:`Mission.from_dict` refuses (named by item and leg).

**Flight** (:class:`MissionLink`): the bridge holds the vehicle neutral while the mission
is read; the mission's parameters go to the controller FMU (instantiated again); at each
leg's start the bridge sends MAV_CMD_DO_SET_MISSION_CURRENT (the vehicle then reports the
leg's item in MISSION_CURRENT, as ArduPilot does in any mode) and a STATUSTEXT with the
leg's verdict; when the guarantee is withdrawn or restored, when the leg arrives (in its
window or not) and when the mission is complete, a STATUSTEXT; when a leg is over (its
arrival and hold) MISSION_ITEM_REACHED with its item and "Reached command #N", as
ArduSub's mission executor sends them -- ArduPilot sends them only while it flies AUTO
itself; here the bridge flies the mission, so it reports. ArduPilot forwards a broadcast
message to its other links, so other ground stations see these too.

**Re-read**: the vehicle's mission changed when MISSION_CURRENT's ``total`` differs from
the items read, when a STATUSTEXT "Flight plan received" or a MISSION_ACK ACCEPTED (an
upload finished) goes by, or MISSION_COUNT answers a request of someone else with another
count. Then the bridge holds the vehicle neutral, downloads again and flies the new
mission from where the vehicle is (its mission time runs on); a download or a mapping that
fails keeps the vehicle neutral and is tried again every ``retry_period`` s. (This
ArduPilot's MISSION_CURRENT has no mission id: an upload of as many items through another
link of the autopilot, whose "Flight plan received" goes to that link only, is not seen.)
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.mission import Mission, MissionError
from controller.mission_plan import REASONS

from .supervision import statustext_chunks

M = mavlink2
MISSION = M.MAV_MISSION_TYPE_MISSION
#: DO_SEND_SCRIPT_MESSAGE ids of the arrival-window convention (docs/missions.md)
WINDOW_ABSOLUTE = 19001
WINDOW_PREVIOUS = 19002
WINDOW_IDS = {WINDOW_ABSOLUTE: "absolute", WINDOW_PREVIOUS: "previous"}
#: m per 1e-7 degree of latitude, as ArduPilot's Location (LATLON_TO_M)
LATLON_TO_M = 0.011131884502145034
FRAMES_REL = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
FRAMES_ABS = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
FRAMES_LOCAL = (M.MAV_FRAME_LOCAL_NED,)
NAV_LEGS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME)
#: controller FMU outputs the progress reports read
PROGRESS_OUTPUTS = ("mission_leg", "mission_done", "leg_guaranteed", "leg_predicted_s", "leg_bound_s",
                    "leg_earliest_s", "leg_window_open_s", "leg_window_close_s", "leg_arrival_s",
                    "leg_replans", "leg_reason", "premise_exceeded")
#: the controller's log line of a refusal or a loss (controller/mission_plan.py,
#: MissionSupervisor._begin_leg and _lose): leg, reason, detail
REFUSAL = re.compile(r"leg (\d+)(?: \([a-z]+\))?: (?:NOT guaranteed|deadline LOST) \(([a-z]+): (.*)\); "
                     r"earliest guaranteed arrival")
#: the controller's log line of a leg's start (its verdict)
STARTED = re.compile(r"leg (\d+) \([a-z]+\): (?:guaranteed|NOT guaranteed)")
#: how long a leg's report waits for that line (s of controller time)
START_WAIT = 0.1
#: the longest detail a verdict's STATUSTEXT carries (the event log has all of it)
STATUSTEXT_DETAIL = 200


def command_name(cmd: int) -> str:
    e = M.enums["MAV_CMD"].get(int(cmd))
    return e.name if e is not None else f"command {int(cmd)}"


def result_name(result: int) -> str:
    e = M.enums["MAV_MISSION_RESULT"].get(int(result))
    return e.name if e is not None else str(result)


class MissionLinkError(RuntimeError):
    """The vehicle's mission cannot be read or flown; the message names the item and why."""

    def __init__(self, message: str, item: int | None = None):
        super().__init__(message)
        self.item = item


@dataclass(frozen=True)
class Item:
    """One downloaded mission item (MISSION_ITEM_INT's fields)."""

    seq: int
    frame: int
    command: int
    params: tuple
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, m) -> "Item":
        return cls(int(m.seq), int(m.frame), int(m.command),
                   (float(m.param1), float(m.param2), float(m.param3), float(m.param4)),
                   int(m.x), int(m.y), float(m.z))


# ---------------------------------------------------------------------------- mapping
def local_ned(item: Item, origin: tuple, home_alt: float) -> tuple:
    """(north, east, down) m of a NAV item in the EKF origin's frame (LOCAL_POSITION_NED)."""
    if item.frame in FRAMES_LOCAL:
        return (item.x * 1e-4, item.y * 1e-4, float(item.z))
    lat0, lon0, alt0 = origin
    if item.frame in FRAMES_REL:
        alt = home_alt + item.z
    elif item.frame in FRAMES_ABS:
        alt = item.z
    else:
        raise MissionLinkError(f"item {item.seq} ({command_name(item.command)}): frame "
                               f"{_frame_name(item.frame)} is not supported (global relative or "
                               f"absolute altitude, or MAV_FRAME_LOCAL_NED)", item.seq)
    north = (item.x - lat0 * 1e7) * LATLON_TO_M
    east = (item.y - lon0 * 1e7) * LATLON_TO_M * math.cos(math.radians(0.5 * (lat0 + item.x * 1e-7)))
    return (north, east, alt0 - alt)


def _frame_name(frame: int) -> str:
    e = M.enums["MAV_FRAME"].get(int(frame))
    return e.name if e is not None else str(frame)


def to_mission(items, origin: tuple, name: str = "vehicle", radius: float = 2.0,
               speed: float = 1.5, home_item: bool = True) -> tuple:
    """The Mission a downloaded item list describes (module docstring), and the notes (items
    skipped, with why). Returns (mission, leg_items, notes): ``leg_items[k]`` is leg k+1's
    item seq. Raises MissionLinkError."""
    items = sorted(items, key=lambda it: it.seq)
    if not items:
        raise MissionLinkError("the vehicle holds no mission (MISSION_COUNT 0): upload one first "
                               "(e.g. MAVProxy's wp load)")
    if home_item and items[0].seq != 0:
        raise MissionLinkError("the mission has no item 0 (home, ArduPilot's convention)", 0)
    home_alt = 0.0
    rest = items
    if home_item:
        home = items[0]
        home_alt = float(home.z) if home.frame in FRAMES_ABS else float(origin[2])
        rest = items[1:]
    legs, leg_items, notes = [], [], []
    window = None             # (seq, ref, earliest, latest, radius) for the next NAV item
    leg_speed = speed
    for it in rest:
        cmd = it.command
        p1, p2, p3, p4 = it.params
        if cmd in NAV_LEGS:
            pos = local_ned(it, origin, home_alt)
            hold = p1
            if not (math.isfinite(hold) and hold >= 0.0):
                raise MissionLinkError(f"item {it.seq} ({command_name(cmd)}): param1 (hold time) must "
                                       f"be >= 0 s, got {hold!r}", it.seq)
            leg = {"type": "waypoint" if not legs else "line",
                   "position": [float(v) for v in pos], "speed_limit": leg_speed, "hold_s": hold}
            r = p2 if cmd == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(p2) and p2 > 0.0 else None
            if window is not None:
                _, ref, e, lt, wr = window
                leg["window"] = [e, lt]
                leg["window_ref"] = ref
                r = wr if wr is not None else r
                window = None
            if r is not None:
                leg["acceptance_radius"] = r
            legs.append(leg)
            leg_items.append(it.seq)
        elif cmd == M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE and int(p1) in WINDOW_IDS:
            if window is not None:
                raise MissionLinkError(f"item {it.seq}: a second arrival window before the leg of "
                                       f"item {window[0]}'s window (one window per leg)", it.seq)
            if not all(math.isfinite(v) for v in (p2, p3, p4)) or p2 < 0 or p3 < 0 or p4 < 0:
                raise MissionLinkError(f"item {it.seq} (arrival window): earliest, latest and radius "
                                       f"must be finite and >= 0, got {p2!r}, {p3!r}, {p4!r}", it.seq)
            latest = p3 if p3 > 0.0 else None
            if latest is not None and latest <= p2:
                raise MissionLinkError(f"item {it.seq} (arrival window): the window closes ({latest:g} s) "
                                       f"before it opens ({p2:g} s)", it.seq)
            window = (it.seq, WINDOW_IDS[int(p1)], p2, latest, p4 if p4 > 0.0 else None)
        elif cmd == M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE:
            notes.append(f"item {it.seq}: DO_SEND_SCRIPT_MESSAGE id {int(p1)} skipped (a message for "
                         "the vehicle's scripts, not an arrival window)")
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if p2 > 0.0 and math.isfinite(p2):
                leg_speed = p2
            elif p2 == -2.0:
                leg_speed = speed
            elif p2 != -1.0:
                raise MissionLinkError(f"item {it.seq} (DO_CHANGE_SPEED): param2 must be a speed > 0 m/s, "
                                       f"-1 (no change) or -2 (default), got {p2!r}", it.seq)
        else:
            raise MissionLinkError(f"item {it.seq}: {command_name(cmd)} is not supported (the bridge "
                                   "flies NAV_WAYPOINT, NAV_LOITER_TIME, DO_CHANGE_SPEED and the "
                                   "arrival-window DO_SEND_SCRIPT_MESSAGE; docs/missions.md)", it.seq)
    if window is not None:
        raise MissionLinkError(f"item {window[0]}: an arrival window with no waypoint after it", window[0])
    if not legs:
        raise MissionLinkError(f"the vehicle's mission has no waypoint ({len(items)} item(s) with home)")
    try:
        mission = Mission.from_dict({"name": name, "acceptance_radius": radius, "speed_limit": speed,
                                     "legs": legs})
    except MissionError as exc:
        seq = leg_items[exc.leg - 1] if exc.leg is not None and exc.leg <= len(leg_items) else None
        where = f"item {seq} (leg {exc.leg}" + (f", {exc.field}" if exc.field else "") + ")" \
            if seq is not None else f"mission ({exc.field})"
        raise MissionLinkError(f"{where}: {exc.detail}", seq) from None
    return mission, leg_items, notes


# ---------------------------------------------------------------------------- download
class MissionDownload:
    """One download of the vehicle's mission (module docstring); ``send(msg)`` puts a message
    on the link, ``mav`` packs them. ``done`` once finished: ``items`` or ``error``."""

    def __init__(self, mav, send, target: tuple, retry: float = 1.0, retries: int = 3):
        self.mav, self.send, self.target = mav, send, target
        self.retry, self.retries = float(retry), int(retries)
        self.count = None
        self.items: dict = {}
        self.error: str | None = None
        self.refused: int | None = None   # the MISSION_ACK result that ended it, if any
        self.done = False
        self._sent = -math.inf
        self._tries = 0
        self.requests = 0

    def start(self, now: float) -> None:
        self._ask(now, fresh=True)

    def _ask(self, now: float, fresh: bool) -> None:
        if fresh:
            self._tries = 0
        self._tries += 1
        self._sent = now
        self.requests += 1
        ts, tc = self.target
        if self.count is None:
            self.send(self.mav.mission_request_list_encode(ts, tc, MISSION))
        else:
            self.send(self.mav.mission_request_int_encode(ts, tc, len(self.items), MISSION))

    def _fail(self, text: str) -> None:
        self.error, self.done = text, True

    def handle(self, msg, now: float) -> bool:
        """A message from the vehicle; True if it was part of this download."""
        if self.done:
            return False
        kind = msg.get_type()
        if int(getattr(msg, "mission_type", MISSION)) != MISSION:
            return False
        if kind == "MISSION_COUNT":
            n = int(msg.count)
            if self.count is None:
                self.count = n
                if n == 0:
                    self._finish()
                else:
                    self._ask(now, fresh=True)
            elif n != self.count:
                self._fail(f"inconsistent counts: MISSION_COUNT said {self.count} item(s), then {n} "
                           f"during the download (after {len(self.items)} item(s)): the mission changed")
            return True
        if kind == "MISSION_ITEM_INT" and self.count is not None:
            if int(msg.seq) == len(self.items):
                self.items[int(msg.seq)] = Item.from_message(msg)
                if len(self.items) == self.count:
                    self._finish()
                else:
                    self._ask(now, fresh=True)
            return True
        if kind == "MISSION_ACK" and int(msg.type) != M.MAV_MISSION_ACCEPTED:
            what = "MISSION_REQUEST_LIST" if self.count is None else f"item {len(self.items)}"
            self.refused = int(msg.type)
            self._fail(f"the vehicle refused {what}: MISSION_ACK {result_name(msg.type)}")
            return True
        return False

    def _finish(self) -> None:
        ts, tc = self.target
        self.send(self.mav.mission_ack_encode(ts, tc, M.MAV_MISSION_ACCEPTED, MISSION))
        self.done = True

    def tick(self, now: float) -> None:
        if self.done or now - self._sent < self.retry:
            return
        if self._tries > self.retries:
            what = ("no MISSION_COUNT for MISSION_REQUEST_LIST" if self.count is None else
                    f"no MISSION_ITEM_INT {len(self.items)} of {self.count}")
            self._fail(f"mission download timed out: {what} after {self._tries} request(s), "
                       f"{self.retry:g} s apart")
            return
        self._ask(now, fresh=False)


# ---------------------------------------------------------------------------- flight
def _brief(detail: str) -> str:
    """``: detail`` for a STATUSTEXT, cut to STATUSTEXT_DETAIL characters ("" if none)."""
    if not detail:
        return ""
    if len(detail) > STATUSTEXT_DETAIL:
        detail = detail[:STATUSTEXT_DETAIL - 3].rstrip() + "..."
    return ": " + detail


class MissionLink:
    """The bridge's mission: download, map, re-read, progress (module docstring).

    ``host`` is the bridge: ``link``, ``clock()``, ``target_system`` / ``target_component``,
    ``readiness.origin``, ``log.event(t, kind, text)``, ``_pump(seconds, until)`` and
    ``reopen_controller(params, t)``.
    """

    def __init__(self, host, radius: float = 2.0, speed: float = 1.5, timeout: float = 10.0,
                 retry: float = 1.0, retries: int = 3, retry_period: float = 5.0):
        self.host = host
        self.radius, self.speed = float(radius), float(speed)
        self.timeout, self.retry, self.retries = float(timeout), float(retry), int(retries)
        self.retry_period = float(retry_period)
        self.download: MissionDownload | None = None
        self.mission: Mission | None = None
        self.items: list = []
        self.leg_items: list = []
        self.notes: list = []
        self.stale: str | None = None      # why the mission must be read again (None: current)
        self.error: str | None = None      # the last download / mapping failure
        self.reads = 0
        self.legs: list = []               # per leg flown: the verdicts reported
        self._port = None
        self._inst = None                  # the controller FMU instance (its log)
        self._seen = 0                     # its log messages read so far
        self._details: dict = {}           # leg -> (reason, detail) of its last refusal or loss
        self._started: set = set()         # legs whose start the controller's log has said
        self._starting = None              # (leg, t): a leg started, its report not yet sent
        self._prev = None
        self._next_try = -math.inf
        self._text_id = 0

    # ------------------------------------------------------------------ reading
    @property
    def hold_reason(self) -> str | None:
        """Why the vehicle must be held neutral now (None: fly)."""
        if self.stale is None:
            return None
        return f"mission: {self.stale}" + (f" ({self.error})" if self.error else "")

    def _origin(self) -> tuple:
        origin = self.host.readiness.origin
        if origin is None:
            raise MissionLinkError("the vehicle reports no EKF origin (GPS_GLOBAL_ORIGIN): global "
                                   "waypoints cannot be placed in its local frame")
        return origin

    def load(self) -> Mission:
        """Download and map the mission now (blocking, the link pumped); MissionLinkError."""
        host = self.host
        if host.readiness.origin is None:
            host.link.send(host.link.mav.command_long_encode(
                host.target_system, host.target_component, M.MAV_CMD_REQUEST_MESSAGE, 0,
                M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))
            host._pump(min(self.timeout, 3.0), lambda: host.readiness.origin is not None)
        # MISSION_CURRENT at 1 Hz (ArduPilot streams it with EXTENDED_STATUS only if asked):
        # its total tells a changed mission
        host.link.send(host.link.mav.command_long_encode(
            host.target_system, host.target_component, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            M.MAVLINK_MSG_ID_MISSION_CURRENT, 1_000_000, 0, 0, 0, 0, 0))
        self._begin(host.clock())
        host._pump(self.timeout, lambda: (self.download.tick(host.clock()) or self.download.done))
        if not self.download.done:
            self.download._fail(f"mission download timed out after {self.timeout:g} s")
        return self._end()

    def _begin(self, now: float) -> None:
        self.download = MissionDownload(self.host.link.mav, self.host.link.send,
                                        (self.host.target_system, self.host.target_component),
                                        self.retry, self.retries)
        self.download.start(now)

    def _end(self) -> Mission:
        d, self.download = self.download, None
        if d.error is not None:
            err = MissionLinkError(d.error)
            err.refused = d.refused
            raise err
        items = [d.items[i] for i in sorted(d.items)]
        mission, leg_items, notes = to_mission(items, self._origin(), "vehicle", self.radius, self.speed)
        self.mission, self.items, self.leg_items, self.notes = mission, items, leg_items, notes
        self.reads += 1
        self.stale = self.error = None
        host = self.host
        host.log.event(None, "mission", f"read {len(items)} item(s) from the vehicle: {len(mission.legs)} "
                       f"leg(s) (items {', '.join(map(str, leg_items))})")
        for note in notes:
            host.log.event(None, "mission", note)
            self.statustext(note, M.MAV_SEVERITY_NOTICE)
        return mission

    def controller_params(self) -> dict:
        """The controller FMU's mission parameters for the mission read."""
        return self.mission.to_params()

    # ------------------------------------------------------------------ messages
    def handle(self, msg, now: float) -> None:
        """A message from the vehicle (the bridge passes MISSION_* and STATUSTEXT texts)."""
        kind = msg.get_type()
        if self.download is not None and self.download.handle(msg, now):
            return
        if kind == "MISSION_CURRENT":
            total = int(msg.total)
            if self.mission is not None and self.stale is None and total != len(self.items) - 1:
                self.changed(f"the vehicle's mission now has {total} item(s), {len(self.items) - 1} were read")
        elif kind == "MISSION_ACK" and int(msg.type) == M.MAV_MISSION_ACCEPTED \
                and int(getattr(msg, "mission_type", MISSION)) == MISSION and self.mission is not None:
            self.changed("an upload to the vehicle was accepted (MISSION_ACK)")
        elif kind == "MISSION_COUNT" and self.mission is not None \
                and int(getattr(msg, "mission_type", MISSION)) == MISSION and int(msg.count) != len(self.items):
            self.changed(f"MISSION_COUNT {int(msg.count)} (to another station), {len(self.items)} were read")

    def statustext_seen(self, text: str) -> None:
        if text.startswith("Flight plan received") and self.mission is not None:
            self.changed("the vehicle received a flight plan")

    def changed(self, why: str) -> None:
        if self.stale is None:
            self.stale = "the vehicle's mission changed: re-reading it"
            self.host.log.event(None, "mission-changed", why + "; holding neutral while it is read again")
            self.statustext("Mission changed on the vehicle: re-reading", M.MAV_SEVERITY_WARNING)
            self._next_try = -math.inf

    def tick(self, now: float, t: float) -> None:
        """Housekeeping (every period): the re-read's download, its mapping, the new controller.
        ``now`` is the local clock (the download's retries: round trips), ``t`` controller
        time (the next attempt after a failure: in lock step the vehicle's time runs faster)."""
        if self.stale is None:
            return
        if self.download is None:
            if t < self._next_try:
                return
            self._begin(now)
            return
        self.download.tick(now)
        if not self.download.done:
            return
        try:
            self._end()
        except MissionLinkError as exc:
            self.error = str(exc)
            if getattr(exc, "refused", None) == M.MAV_MISSION_DENIED:
                # someone is uploading (ArduPilot denies downloads meanwhile): look again soon
                self._next_try = t + self.retry
                self.host.log.event(t, "mission", "the vehicle is receiving a mission: reading it "
                                    f"once the upload is over (again in {self.retry:g} s)")
                return
            self._next_try = t + self.retry_period
            self.host.log.event(t, "mission-error", f"{exc}; vehicle held neutral, trying again in "
                                f"{self.retry_period:g} s")
            self.statustext(f"Mission not flown: {exc}", M.MAV_SEVERITY_ERROR)
            return
        self.host.reopen_controller(self.controller_params(), t)
        self._prev = None
        self.statustext(f"Mission re-read: {len(self.mission.legs)} legs", M.MAV_SEVERITY_INFO)

    # ------------------------------------------------------------------ progress
    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        link = self.host.link
        chunks = statustext_chunks(text)
        ident = 0
        if len(chunks) > 1:           # one non-zero id per chunked text, as ArduPilot does
            self._text_id = self._text_id % 65535 + 1
            ident = self._text_id
        for i, chunk in enumerate(chunks):
            link.send(link.mav.statustext_encode(severity, chunk.encode(), ident, i))

    def attach(self, controller) -> None:
        """Read the progress outputs of this controller FMU instance from now on."""
        from controller.cosim.master import RealPort

        from .fmu_host import fmu_call
        self._port = RealPort(controller.inst, list(PROGRESS_OUTPUTS))
        # The reasons of a refusal are text, in the controller's log (FMI logger): pythonfmu
        # hands its log to the logger only with debug logging on.
        self._inst = controller.inst
        with fmu_call():
            controller.inst.fmu.setDebugLogging(True, [])
        self._seen = len(controller.inst.messages)
        self._details, self._started, self._starting = {}, set(), None
        self._prev = None

    def _read_log(self, t: float) -> None:
        """The controller's new mission log lines: to the event log (``mission-plan``), and
        each refusal's or loss's detail kept for the leg's report."""
        msgs = self._inst.messages if self._inst is not None else []
        new, self._seen = msgs[self._seen:], len(msgs)
        for _, text in new:
            head, sep, body = text.partition(": mission ")
            if not sep:
                continue
            body = body.split(": ", 1)[-1]          # after the mission's name
            self.host.log.event(t, "mission-plan", body)
            m = STARTED.match(body)
            if m is not None:
                self._started.add(int(m.group(1)))
            m = REFUSAL.search(body)
            if m is not None:
                self._details[int(m.group(1))] = (m.group(2), m.group(3))

    def _detail(self, k: int, reason: str) -> str:
        got = self._details.get(k)
        return got[1] if got is not None and got[0] == reason else ""

    def after_step(self, t: float) -> None:
        """After a controller step at t: report what changed (module docstring)."""
        if self._port is None or self.mission is None or self.stale is not None:
            return
        from .fmu_host import fmu_call
        with fmu_call():
            v = self._port.get()
        self._read_log(t)
        cur = dict(zip(PROGRESS_OUTPUTS, (float(x) for x in v)))
        prev, self._prev = self._prev, cur
        k = int(round(cur["mission_leg"]))
        if k < 1 or k > len(self.leg_items):
            return
        if prev is None or int(round(prev["mission_leg"])) != k:
            if prev is not None and int(round(prev["mission_leg"])) >= 1:
                self._leg_over(int(round(prev["mission_leg"])), t)
            self._starting = (k, t)
        if self._starting is not None:
            # The outputs show a new leg from the FMU's evaluation ahead of its step; its
            # verdict's log line (the reasons) comes with the step that commits it, a period
            # later: the leg's report waits for that line (a few periods at most).
            k0, t0 = self._starting
            if k0 not in self._started and t - t0 < START_WAIT:
                return
            self._starting = None
            self._leg_start(k0, cur, t0)
            return
        row = self.legs[-1]
        g, g0 = cur["leg_guaranteed"] > 0.5, prev["leg_guaranteed"] > 0.5
        reason = REASONS.get(int(round(cur["leg_reason"])), "?")
        if g0 and not g:
            row["lost_at_s"] = t
            detail = self._detail(k, reason)
            row["lost_reason"], row["lost_detail"] = reason, detail
            text = f"Leg {k}: deadline guarantee withdrawn ({reason}) at {t:.1f} s"
            self.host.log.event(t, "mission-leg", text + (f": {detail}" if detail else ""))
            self.statustext(text + _brief(detail), M.MAV_SEVERITY_WARNING)
        elif g and not g0:
            row.setdefault("restored_at_s", []).append(t)
            text = f"Leg {k}: guarantee restored, arrival by {cur['leg_bound_s']:.1f} s"
            self.host.log.event(t, "mission-leg", text)
            self.statustext(text, M.MAV_SEVERITY_INFO)
        if cur["premise_exceeded"] > 0.5 and prev["premise_exceeded"] < 0.5:
            self.statustext(f"Leg {k}: observed disturbance exceeds the declared bound",
                            M.MAV_SEVERITY_WARNING)
        if cur["leg_arrival_s"] > 0.0 and prev["leg_arrival_s"] <= 0.0:
            a = cur["leg_arrival_s"]
            w0, w1 = row["window_s"]
            inside = a >= w0 - 1e-9 and (w1 is None or a <= w1 + 1e-9)
            row.update(arrival_s=a, in_window=inside, guaranteed_at_arrival=g,
                       replans=int(round(cur["leg_replans"])))
            self.statustext(f"Leg {k} arrived at {a:.1f} s: " + ("in its window" if inside else
                            ("EARLY" if a < w0 else "LATE")) + (" (guaranteed)" if g else ""),
                            M.MAV_SEVERITY_INFO if inside else M.MAV_SEVERITY_WARNING)
        if cur["mission_done"] > 0.5 and prev["mission_done"] < 0.5:
            self._leg_over(k, t)
            n_in = sum(1 for r in self.legs if r.get("in_window"))
            self.statustext(f"Mission complete: {n_in} of {len(self.legs)} legs in their window",
                            M.MAV_SEVERITY_INFO)

    def _leg_start(self, k: int, cur: dict, t: float) -> None:
        seq = self.leg_items[k - 1]
        host = self.host
        host.link.send(host.link.mav.command_long_encode(
            host.target_system, host.target_component, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0,
            seq, 0, 0, 0, 0, 0, 0))
        g = cur["leg_guaranteed"] > 0.5
        w1 = cur["leg_window_close_s"]
        window = [cur["leg_window_open_s"], w1 if w1 > 0.0 else None]
        reason = REASONS.get(int(round(cur["leg_reason"])), "?")
        detail = "" if g else self._detail(k, reason)
        self.legs.append({"leg": k, "item": seq, "start_s": t, "guaranteed": g, "window_s": window,
                          "predicted_arrival_s": cur["leg_predicted_s"], "bound_s": cur["leg_bound_s"],
                          "earliest_guaranteed_s": cur["leg_earliest_s"], "reason": "ok" if g else reason,
                          "detail": detail, "arrival_s": None, "in_window": None, "reached_s": None})
        ws = f"[{window[0]:.0f}, {'-' if window[1] is None else format(window[1], '.0f')}] s"
        if g:
            text = f"Leg {k} (item {seq}): guaranteed, arrival by {cur['leg_bound_s']:.1f} s in {ws}"
        else:
            text = (f"Leg {k} (item {seq}): NOT guaranteed ({reason}); earliest "
                    f"{cur['leg_earliest_s']:.1f} s, window {ws}")
        # the check's own words: all in the event log, the first STATUSTEXT_DETAIL characters
        # on the link (a ground station shows them as one message: 50-character chunks)
        host.log.event(t, "mission-leg", text + (f": {detail}" if detail else ""))
        self.statustext(text + _brief(detail), M.MAV_SEVERITY_INFO if g else M.MAV_SEVERITY_WARNING)

    def _leg_over(self, k: int, t: float) -> None:
        """Leg k's arrival and hold are over: MISSION_ITEM_REACHED and ArduSub's text."""
        row = next((r for r in reversed(self.legs) if r["leg"] == k), None)
        if row is None or row["reached_s"] is not None:
            return
        row["reached_s"] = t
        seq = self.leg_items[k - 1]
        self.host.link.send(self.host.link.mav.mission_item_reached_encode(seq))
        self.statustext(f"Reached command #{seq}")

    def summary(self) -> dict:
        return {"reads": self.reads, "items": len(self.items), "leg_items": list(self.leg_items),
                "positions_m": [list(leg.position) for leg in self.mission.legs] if self.mission else [],
                "notes": list(self.notes), "legs": [dict(r) for r in self.legs],
                "error": self.error, "stale": self.stale}
