"""Live link (paper Fig. 1, steps 3, 5, 6): FAPs streamed over UDP to a distant synthesis,
which checks them against the model and asks back for regions of interest to re-process.

Why UDP: a late frame is worth nothing to an animation, so there is no point waiting for a
lost one (TCP would hold every later frame behind it); each packet stands alone, so a loss
costs one frame. The receiver orders by frame number, drops duplicates, keeps the newest
for display and every frame for the recording.

Wire format (version 1, all integers big-endian):

* ``FAP`` frame, 9 bytes, sent every frame, bit-packed:
  session (4 bits) | frame number mod 4096 (12) | capture time minus the nominal time
  frame / fps, in units of 2 ms, signed (8: +-256 ms) | eight values, 6 bits each, signed,
  in FAP_ORDER, each the FAP divided by its STEP (rounded, clamped). 72 bits: 1,800 bit/s
  at 25 fps. The FAPs not sent follow from these, as the tracker measures them:
  3 = max(0, -52) (the same outer lower point), 6, 7, 12, 13 = 53, 54, 59, 60 (the inner
  corners copy the outer ones).
* ``HELLO``, every HELLO_EVERY frames and at the start: b"LTH1", session (uint32), fps
  (float32), stream start (uint64, microseconds since the epoch), then the count and the
  numbers of the FAPs the stream carries (its mask) and their steps.
* ``ROI`` request, receiver to sender: b"LTR1", session (uint32), frame (uint32), a byte
  with one bit per control point (POINT_NAMES order) to re-process.
* ``ANSWER``, sender to receiver: b"LTA1", session (uint32), frame (uint32), a point count,
  per point its index (uint8), action (uint8: 0 kept, 1 re-segmented, 2 replaced), x, y
  (float32, frame pixels), then the frame's eight FAP values again (int16).

A restarted sender starts a new session (another id): the receiver starts a new take.
"""

from __future__ import annotations

import collections
import socket
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from ..analysis.tracker import compile_loops
from ..errors import LiptrackError
from ..io.fapfile import FAP_COUNT, FapStream
from ..model.calibration import head_pose
from ..model.dynamics import DynamicsParams, StreamFilter
from ..model.faps import FAP_NUMBERS, fap_columns, points_to_faps
from ..names import ACTIONS, POINT_NAMES

#: The FAPs on the wire, and the FAPU per step of each (52 moves most: the jaw).
#: The receiver's UDP port unless told otherwise.
LIVE_PORT = 9817
FAP_ORDER = (4, 5, 51, 52, 53, 54, 59, 60)
STEPS = {4: 16, 5: 16, 51: 16, 52: 32, 53: 16, 54: 16, 59: 16, 60: 16}
HELLO_EVERY = 100  # frames (4 s at 25 fps: 74 bit/s of the budget)
OFFSET_UNIT_MS = 2.0
FAP_BYTES = 9
HELLO, ROI, ANSWER = b"LTH1", b"LTR1", b"LTA1"


class LinkError(LiptrackError):
    """A live link that cannot be set up (an address that does not resolve, a bad port)."""


class ProtocolError(ValueError):
    pass


def _reason(exc: ProtocolError) -> str:
    """A dropped packet's reason, as counted: the message's opening words."""
    return str(exc).split(":")[0][:60]


# -- encoding ----------------------------------------------------------------------------------


def encode_fap(session: int, frame: int, offset_ms: float, faps: dict[int, float]) -> bytes:
    """A FAP frame packet (9 bytes)."""
    bits = (session & 0xF) << 68 | (frame & 0xFFF) << 56
    bits |= (int(np.clip(round(offset_ms / OFFSET_UNIT_MS), -128, 127)) & 0xFF) << 48
    for i, n in enumerate(FAP_ORDER):
        q = int(np.clip(round(faps.get(n, 0.0) / STEPS[n]), -32, 31))
        bits |= (q & 0x3F) << (42 - 6 * i)
    return bits.to_bytes(FAP_BYTES, "big")


def _signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def decode_fap(packet: bytes) -> tuple[int, int, float, dict[int, int]]:
    """(session, frame mod 4096, offset ms, all the stream's FAPs) of a FAP packet."""
    if len(packet) != FAP_BYTES:
        raise ProtocolError(f"a FAP packet is {FAP_BYTES} bytes, not {len(packet)}")
    bits = int.from_bytes(packet, "big")
    session, frame = bits >> 68 & 0xF, bits >> 56 & 0xFFF
    offset = _signed(bits >> 48 & 0xFF, 8) * OFFSET_UNIT_MS
    values = {n: _signed(bits >> (42 - 6 * i) & 0x3F, 6) * STEPS[n] for i, n in enumerate(FAP_ORDER)}
    return session, frame, offset, complete(values)


def complete(values: dict[int, int]) -> dict[int, int]:
    """All the tracker's FAPs from the eight on the wire (see the module's notes)."""
    out = dict(values)
    out[3] = max(0, -values[52])
    out[6], out[7], out[12], out[13] = values[53], values[54], values[59], values[60]
    return {n: int(out[n]) for n in FAP_NUMBERS}


def encode_hello(session: int, fps: float, start_us: int) -> bytes:
    body = struct.pack(">IfQB", session, fps, start_us, len(FAP_ORDER))
    body += bytes(FAP_ORDER) + bytes(STEPS[n] for n in FAP_ORDER)
    return HELLO + body


HELLO_BYTES = 21 + 2 * len(FAP_ORDER)
MAX_FPS = 240.0


def decode_hello(packet: bytes) -> tuple[int, float, int]:
    """(session, fps, stream start in microseconds) of a HELLO; ProtocolError for anything
    malformed (its length, a frame rate that is no rate, another FAP order)."""
    if len(packet) != HELLO_BYTES or packet[:4] != HELLO:
        raise ProtocolError(f"a HELLO is {HELLO_BYTES} bytes starting {HELLO!r}, not {len(packet)}")
    session, fps, start, count = struct.unpack_from(">IfQB", packet, 4)
    if not (np.isfinite(fps) and 0.0 < fps <= MAX_FPS):
        raise ProtocolError(f"a HELLO with {fps} frames a second")
    order = tuple(packet[21 : 21 + count])
    if order != FAP_ORDER:
        raise ProtocolError(f"the stream carries FAPs {order}; this receiver reads {FAP_ORDER}")
    return session, float(fps), start


def encode_roi(session: int, frame: int, points: list[str]) -> bytes:
    mask = sum(1 << POINT_NAMES.index(p) for p in points)
    return ROI + struct.pack(">IIB", session, frame, mask)


ROI_BYTES = 13


def decode_roi(packet: bytes) -> tuple[int, int, list[str]]:
    if len(packet) != ROI_BYTES or packet[:4] != ROI:
        raise ProtocolError(f"an ROI request is {ROI_BYTES} bytes starting {ROI!r}, not {len(packet)}")
    session, frame, mask = struct.unpack_from(">IIB", packet, 4)
    if mask == 0 or mask >> len(POINT_NAMES):
        raise ProtocolError(f"an ROI request for points {mask:#x}")
    return session, frame, [n for i, n in enumerate(POINT_NAMES) if mask >> i & 1]


def encode_answer(session: int, frame: int, points: list[tuple[str, str, float, float]], faps: dict) -> bytes:
    body = struct.pack(">IIB", session, frame, len(points))
    for name, action, x, y in points:
        body += struct.pack(">BBff", POINT_NAMES.index(name), ACTIONS.index(action), x, y)
    values = (int(np.clip(round(faps.get(n, 0)), -32 * STEPS[n], 31 * STEPS[n])) for n in FAP_ORDER)
    body += struct.pack(f">{len(FAP_ORDER)}h", *values)
    return ANSWER + body


def decode_answer(packet: bytes) -> tuple[int, int, list[tuple[str, str, float, float]], dict[int, int]]:
    """An ANSWER's session, frame, points and FAPs; ProtocolError for anything malformed:
    its length, a point or an action that does not exist, a position that is no number,
    FAP values beyond the wire's range."""
    if len(packet) < 13 or packet[:4] != ANSWER:
        raise ProtocolError(f"an ANSWER is at least 13 bytes starting {ANSWER!r}, not {len(packet)}")
    session, frame, count = struct.unpack_from(">IIB", packet, 4)
    if count > len(POINT_NAMES) or len(packet) != 13 + 10 * count + 2 * len(FAP_ORDER):
        raise ProtocolError(f"an ANSWER of {len(packet)} bytes for {count} points")
    offset, points = 13, []
    for _ in range(count):
        index, action, x, y = struct.unpack_from(">BBff", packet, offset)
        if index >= len(POINT_NAMES) or action >= len(ACTIONS) or not (np.isfinite(x) and np.isfinite(y)):
            raise ProtocolError(f"an ANSWER with point {index}, action {action}, at ({x}, {y})")
        points.append((POINT_NAMES[index], ACTIONS[action], x, y))
        offset += 10
    values = struct.unpack_from(f">{len(FAP_ORDER)}h", packet, offset)
    for n, v in zip(FAP_ORDER, values, strict=True):
        if not -32 * STEPS[n] <= v <= 31 * STEPS[n]:
            raise ProtocolError(f"an ANSWER with FAP {n} = {v}, beyond what the wire carries")
    return session, frame, points, complete(dict(zip(FAP_ORDER, values, strict=True)))


# -- the sender ----------------------------------------------------------------------------------


class Animator:
    """FAPs of each checked frame, online: the feedback loop's calibration and head pose,
    then the causal second-order filter (no median of three: a frame of latency)."""

    def __init__(self, fps: float, mirrored: bool = False, dynamics: DynamicsParams | None = None):
        self.fps, self.mirrored = fps, mirrored
        self.filter = StreamFilter(fps, dynamics or DynamicsParams())
        self.last = {n: 0.0 for n in FAP_NUMBERS}

    def raw(self, result, calibration) -> dict[int, float]:
        pose = head_pose(result, calibration)
        return points_to_faps(result.points, calibration, pose, self.mirrored)

    def __call__(self, result, calibration) -> tuple[dict[int, float], dict | None]:
        """The frame's filtered FAPs (a lost frame holds the last pose, and so do the FAPs
        of points the loop found occluded), and its raw ones."""
        raw = None
        if result.tracked and calibration is not None:
            raw = self.raw(result, calibration)
            measured = np.array([raw[n] for n in FAP_NUMBERS])
            if result.occluded:
                held = fap_columns(tuple(result.occluded), self.mirrored)
                measured[held] = [self.last[FAP_NUMBERS[c]] for c in held]
            values = self.filter(measured)
            self.last = dict(zip(FAP_NUMBERS, values.tolist(), strict=True))
        return self.last, raw


#: ROI requests answered at most this many a second (each is a zoomed re-segmentation).
ROI_RATE = 25


@dataclass
class SentFrame:
    frame: int
    image: np.ndarray
    result: object  # FrameResult, as checked by the loop
    faps: dict  # as streamed (filtered)
    raw: dict | None = None  # before the filter


class Sender:
    """Tracks frames (tracker + feedback loop), streams their FAPs, answers ROI requests
    from the frames it still holds (the last ``keep`` frames)."""

    def __init__(
        self, address: tuple[str, int], fps: float, width: int, height: int, keep: int = 100, **loop
    ):
        from ..analysis.tracker import Tracker
        from ..loop.feedback import FeedbackLoop

        self.address = resolve(address)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Connected: bound to the interface that reaches the receiver (not every interface),
        # and the system passes on only the receiver's packets (ROI requests from anyone
        # else never arrive).
        self.socket.connect(self.address)
        self.socket.setblocking(False)
        self.session = int.from_bytes(np.random.default_rng().bytes(4), "big") | 1
        self.fps = fps
        self.start_us = time.time_ns() // 1000
        compile_loops()  # a stream is long work: compiled before its first frame (kernels)
        self.tracker = Tracker(fps=fps)
        self.loop = FeedbackLoop(width, height, **loop)
        self.animator = Animator(fps, loop.get("mirrored", False))
        self.held: collections.OrderedDict[int, SentFrame] = collections.OrderedDict()
        self.keep = keep
        self.sent = 0
        self.bytes = 0
        self.answered = 0
        self.dropped: collections.Counter = collections.Counter()
        self._answer_times: collections.deque = collections.deque(maxlen=ROI_RATE)
        self.capture_times: dict[int, float] = {}

    def _send(self, packet: bytes) -> None:
        try:
            self.socket.send(packet)
        except OSError:
            return  # no receiver yet (connection refused on loopback): the stream goes on
        self.bytes += len(packet)

    def push(self, image: np.ndarray, index: int, captured: float | None = None) -> list:
        """Track one frame and send what is ready (the loop holds frames until the neutral)."""
        captured = time.time() if captured is None else captured
        if not self.capture_times and self.sent == 0:
            # The stream's clock: frame 0 at the first capture (timestamps travel as offsets
            # from it, so it must be near).
            self.start_us = int((captured - index / self.fps) * 1e6)
        self.capture_times[index] = captured
        result = self.tracker.track(image, index, index / self.fps)
        ready = self.loop.push(image, result)
        for image, done in ready:
            self._stream(image, done)
        self.poll()
        return ready

    def finish(self) -> None:
        for image, done in self.loop.finish():
            self._stream(image, done)

    def announce(self) -> None:
        """Send the session's HELLO now (it also goes out every HELLO_EVERY frames, for a
        receiver that starts late)."""
        self._send(encode_hello(self.session, self.fps, self.start_us))

    def _stream(self, image, result) -> None:
        calibration = self.loop.neutral  # the FAPs' neutral (None until it is found)
        faps, raw = self.animator(result, calibration)
        if self.sent % HELLO_EVERY == 0:
            self.announce()
        captured = self.capture_times.pop(result.frame, time.time())
        offset_ms = (captured - self.start_us / 1e6 - result.frame / self.fps) * 1000.0
        self._send(encode_fap(self.session, result.frame, offset_ms, faps))
        self.sent += 1
        self.held[result.frame] = SentFrame(result.frame, image, result, dict(faps), raw)
        while len(self.held) > self.keep:
            self.held.popitem(last=False)

    def poll(self, budget: int = 100) -> None:
        """Answer the ROI requests that arrived (from the receiver only: the socket is
        connected to it), at most ROI_RATE a second; anything else is counted and dropped."""
        for _ in range(budget):
            try:
                packet = self.socket.recv(2048)
            except (BlockingIOError, ConnectionRefusedError, OSError):
                return
            try:
                session, frame, points = decode_roi(packet)
            except ProtocolError as exc:
                self.dropped[_reason(exc)] += 1
                continue
            if session != self.session or frame not in self.held or self.loop.feedback is None:
                self.dropped["an ROI request for no frame held"] += 1
                continue
            now = time.monotonic()
            if len(self._answer_times) == ROI_RATE and now - self._answer_times[0] < 1.0:
                self.dropped["ROI requests beyond the rate"] += 1
                continue
            self._answer_times.append(now)
            self._answer(self.held[frame], points)

    def _answer(self, held: SentFrame, names: list[str]) -> None:
        checks = self.loop.feedback.recheck(held.image, held.result, names)
        raw = self.animator.raw(held.result, self.loop.neutral)
        if held.raw is not None:  # what the correction changes, on the streamed (filtered) values
            held.faps = {n: held.faps[n] + raw[n] - held.raw[n] for n in FAP_NUMBERS}
        held.raw = raw
        points = [(c.point, c.action, *held.result.points[c.point]) for c in checks]
        self._send(encode_answer(self.session, held.frame, points, held.faps))
        self.answered += 1


def resolve(address: tuple[str, int]) -> tuple[str, int]:
    """``(host, port)`` with the host resolved to an IPv4 address; ValueError naming the
    problem for a port out of range or a host that does not resolve (LinkError)."""
    host, port = address
    if not isinstance(port, int) or not 0 < port < 65536:
        raise LinkError(f"{host}:{port}: the port must be 1..65535")
    try:
        return socket.gethostbyname(host), port
    except (OSError, UnicodeError) as exc:
        raise LinkError(f"{host}: cannot be resolved ({exc})") from None


# -- the receiver ----------------------------------------------------------------------------------


#: The most takes (sender sessions) one receiver keeps and writes.
MAX_TAKES = 16
#: A take spans at most this long (its .fap and memory with it).
MAX_TAKE_SECONDS = 3600.0
#: A frame this far beyond the newest must agree with the stream's clock within CLOCK_SLACK.
MAX_AHEAD_SECONDS = 2.0
CLOCK_SLACK_SECONDS = 10.0
#: A HELLO's stream start must lie within this of the receiver's clock.
MAX_CLOCK_SKEW_SECONDS = 86400.0
#: ROI requests awaiting an answer, at most.
MAX_REQUESTS = 4096

#: FAPU: beyond this the receiver's rules call a frame inconsistent (0.3 MNS).
CHECK_LIMIT = 300


@dataclass
class Take:
    """What one sender session sent: every frame that arrived, by frame number."""

    session: int
    fps: float
    start_us: int
    address: tuple | None = None  # the sender's: only its packets belong to the take
    first: int | None = None  # the lowest frame that arrived
    frames: dict[int, dict] = field(default_factory=dict)
    latency_ms: dict[int, float] = field(default_factory=dict)
    corrected: dict[int, list] = field(default_factory=dict)
    duplicates: int = 0
    highest: int = -1

    def unwrap(self, frame12: int, arrived: float | None = None) -> int:
        """The full frame number of a 12-bit one: the nearest to the highest seen, or for
        the first (a receiver that joined late) to the frame the stream's clock says."""
        if self.highest >= 0:
            near = self.highest
        elif arrived is not None:
            near = max(0, round((arrived - self.start_us / 1e6) * self.fps))
        else:
            return frame12
        base = near - (near & 0xFFF)
        candidates = [c for c in (base - 4096 + frame12, base + frame12, base + 4096 + frame12) if c >= 0]
        return min(candidates, key=lambda c: abs(c - near))

    def accepts(self, frame: int, arrived: float) -> str:
        """Why ``frame`` cannot belong to the take (empty: it can). A frame far beyond the
        newest must agree with the stream's clock, and a take spans at most MAX_TAKE_SECONDS:
        so memory grows with the packets a sender sends, not with the numbers it writes."""
        if self.first is not None and frame - self.first >= MAX_TAKE_SECONDS * self.fps:
            return "beyond the longest take"
        if self.highest >= 0 and frame > self.highest + MAX_AHEAD_SECONDS * self.fps:
            clock = (arrived - self.start_us / 1e6) * self.fps
            if abs(frame - clock) > CLOCK_SLACK_SECONDS * self.fps:
                return "far ahead of the stream and of its clock"
        return ""

    def fap_stream(self, name: str) -> FapStream:
        """The frames that arrived, in order from the first, as a .fap stream (missing frames
        hold the last)."""
        first = self.first if self.first is not None else 0
        count = self.highest + 1 - first if self.frames else 0
        values = np.zeros((count, FAP_COUNT), np.int32)
        last = {n: 0 for n in FAP_NUMBERS}
        for i in range(count):
            last = self.frames.get(first + i, last)
            for n, v in last.items():
                values[i, n - 1] = v
        mask = np.zeros(FAP_COUNT, bool)
        mask[[n - 1 for n in FAP_NUMBERS]] = True
        return FapStream(name, self.fps, mask, values)


class Receiver:
    """Receives a FAP stream; checks each frame against the model's rules; asks the sender
    to re-process the points of frames that break them; keeps every take.

    ``poll()`` reads what has arrived (never blocks); ``newest`` is the latest frame's FAPs
    (the one to show: a slow display skips, the recording does not).

    It survives anything the network brings: every packet that is malformed, out of range
    or from another address than its take's sender is counted in ``dropped`` (by reason)
    and dropped; the takes (at most MAX_TAKES) grow with the packets their senders send,
    not with the numbers the packets carry. There is no authentication: a host that can
    forge the sender's address can feed frames (see the README).
    """

    def __init__(self, port: int = 0, host: str = "127.0.0.1", check: bool = True, queue: int = 64):
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((host, port))
        self.socket.setblocking(False)
        self.port = self.socket.getsockname()[1]
        self.takes: list[Take] = []
        # Packets before their HELLO (a receiver that joined late): (packet, arrived, address).
        self.pending: collections.deque = collections.deque(maxlen=queue)
        self.newest: tuple[int, dict] | None = None
        self.check = check
        self.requested: set[tuple] = set()  # (sender address, session, frame) asked for
        self.received = 0
        self.dropped: collections.Counter = collections.Counter()

    @property
    def take(self) -> Take | None:
        return self.takes[-1] if self.takes else None

    def poll(self, budget: int = 1000) -> int:
        """Handle up to ``budget`` packets that arrived; returns how many."""
        handled = 0
        while handled < budget:
            try:
                packet, address = self.socket.recvfrom(2048)
            except (BlockingIOError, OSError):
                break
            handled += 1
            self.received += 1
            now = time.time()
            try:
                if packet[:4] == HELLO:
                    self._hello(packet, address, now)
                elif packet[:4] == ANSWER:
                    self._answer(packet, address)
                elif len(packet) == FAP_BYTES:
                    self.pending.append((packet, now, address))
                else:
                    raise ProtocolError("not a packet of this link")
            except ProtocolError as exc:
                self.dropped[_reason(exc)] += 1
            self._drain()
        return handled

    def _hello(self, packet: bytes, address, now: float) -> None:
        session, fps, start = decode_hello(packet)
        if abs(start / 1e6 - now) > MAX_CLOCK_SKEW_SECONDS:
            raise ProtocolError("a HELLO whose stream start is days away from this clock")
        if any(t.session == session and t.address == address for t in self.takes):
            return
        if len(self.takes) >= MAX_TAKES:
            raise ProtocolError(f"a HELLO beyond the {MAX_TAKES} takes a receiver keeps")
        self.takes.append(Take(session, fps, start, address))  # a new sender, or one restarted

    def _drain(self) -> None:
        keep = collections.deque(maxlen=self.pending.maxlen)
        while self.pending:
            packet, arrived, address = self.pending.popleft()
            session4 = packet[0] >> 4
            take = next(
                (t for t in reversed(self.takes) if t.session & 0xF == session4 and t.address == address),
                None,
            )
            if take is None:
                keep.append((packet, arrived, address))  # its HELLO has not come yet
                continue
            _, frame12, offset, faps = decode_fap(packet)
            frame = take.unwrap(frame12, arrived)
            refused = take.accepts(frame, arrived)
            if refused:
                self.dropped[f"a frame {refused}"] += 1
                continue
            if frame in take.frames:
                take.duplicates += 1
                continue
            take.frames[frame] = faps
            take.first = frame if take.first is None else min(take.first, frame)
            captured = take.start_us / 1e6 + frame / take.fps + offset / 1000.0
            take.latency_ms[frame] = (arrived - captured) * 1000.0
            if frame > take.highest:
                take.highest = frame
                self.newest = (frame, faps)
            if self.check:
                self._check(take, frame, faps)
        self.pending = keep

    def _check(self, take: Take, frame: int, faps: dict) -> None:
        """The model's rules on the FAPs alone: lips keep their thickness (inner and outer
        mid-lip FAPs move together), corners move alike. A frame that breaks one is sent
        back, to the take's sender only."""
        points = []
        if abs(faps[4] - faps[51]) > CHECK_LIMIT:
            points += ["outer_upper", "inner_upper"]
        if abs(faps[5] - faps[52]) > CHECK_LIMIT:
            points += ["outer_lower", "inner_lower"]
        if abs(faps[53] - faps[54]) > CHECK_LIMIT or abs(faps[59] - faps[60]) > CHECK_LIMIT:
            points += ["corner_left", "corner_right"]
        key = (take.address, take.session, frame)
        if points and key not in self.requested and take.address is not None:
            if len(self.requested) >= MAX_REQUESTS:
                self.requested.clear()  # the oldest requests' answers are long due
            self.requested.add(key)
            try:
                self.socket.sendto(encode_roi(take.session, frame, points), take.address)
            except OSError:
                pass  # the sender is gone: its take stays as it is

    def _answer(self, packet: bytes, address) -> None:
        session, frame, points, faps = decode_answer(packet)
        take = next((t for t in self.takes if t.session == session and t.address == address), None)
        if take is None or (address, session, frame) not in self.requested:
            raise ProtocolError("an ANSWER to no request of this receiver")
        take.frames[frame] = faps
        take.corrected[frame] = points


# -- the two ends as programs ---------------------------------------------------------------------


class CameraFrames:
    """Frames of a camera (OpenCV's capture), as the footage loop expects them."""

    def __init__(self, index: int):
        import cv2

        # OpenCV's own messages about absent devices would add lines to ours.
        cv2.setLogLevel(0)  # silent
        self.capture = cv2.VideoCapture(index)
        if not self.capture.isOpened():
            raise OSError(f"camera {index}: cannot be opened")
        self.fps = float(self.capture.get(cv2.CAP_PROP_FPS) or 30.0) or 30.0
        ok, first = self.capture.read()
        if not ok:
            raise OSError(f"camera {index}: gives no picture")
        self.height, self.width = first.shape[:2]
        self._first = first
        self.frame_count = 0

    def __iter__(self):
        from ..io.footage import Frame

        index, image = 0, self._first
        while image is not None:
            yield Frame(index, index / self.fps, image, None)
            ok, image = self.capture.read()
            image = image if ok else None
            index += 1


def send(frames, address, realtime: bool = False, limit: int = 0, on_frame=None, **loop) -> dict:
    """Track and stream ``frames`` (footage or a camera) to ``address``; at the footage's
    rate when ``realtime``. Returns what was sent and how long each frame took to track."""
    from .session import one_thread_per_library  # here: a receiver does without the session's imports

    sender = Sender(address, frames.fps, frames.width, frames.height, **loop)
    start = time.perf_counter()
    work_ms = []
    count = 0
    with one_thread_per_library():
        try:
            for frame in frames:
                if limit and count >= limit:
                    break
                if realtime:  # wait for the frame's time, as a camera would deliver it
                    delay = start + frame.index / frames.fps - time.perf_counter()
                    while delay > 0:
                        sender.poll()
                        time.sleep(min(delay, 0.005))
                        delay = start + frame.index / frames.fps - time.perf_counter()
                t0 = time.perf_counter()
                sender.push(frame.image, frame.index, captured=time.time())
                work_ms.append((time.perf_counter() - t0) * 1e3)
                count += 1
                if on_frame is not None:
                    on_frame(sender)
        finally:
            sender.finish()
            end = time.perf_counter() + 0.2  # answer the last requests
            while time.perf_counter() < end:
                sender.poll()
                time.sleep(0.01)
    seconds = count / frames.fps if count else 0.0
    return {
        "frames": sender.sent,
        "bytes": sender.bytes,
        "fap_bit_rate": FAP_BYTES * 8 * frames.fps,
        "bit_rate": sender.bytes * 8 / seconds if seconds else 0.0,
        "answered": sender.answered,
        "work_ms": work_ms,
        "session": sender.session,
    }


def receive(receiver: Receiver, seconds: float | None = None, idle: float = 3.0, on_frame=None) -> Receiver:
    """Receive until ``seconds`` have passed, or ``idle`` seconds without a packet once the
    stream has begun (Ctrl-C stops as well); ``on_frame(receiver)`` after each new frame."""
    import select

    start = last = time.perf_counter()
    newest = None
    try:
        while True:
            now = time.perf_counter()
            if seconds is not None and now - start >= seconds:
                break
            if receiver.received and now - last >= idle:
                break
            ready, _, _ = select.select([receiver.socket], [], [], 0.05)
            if ready and receiver.poll():
                last = time.perf_counter()
                if on_frame is not None and receiver.newest is not None and receiver.newest != newest:
                    newest = receiver.newest
                    on_frame(receiver)
    except KeyboardInterrupt:
        pass
    return receiver


def write_takes(receiver: Receiver, fap=None, usd=None, rig=None) -> list:
    """Each take's frames as .fap and USD (take 2 onwards: NAME.take2.fap ...)."""
    from pathlib import Path

    from ..io.export import Animation, write_usd
    from ..io.fapfile import write_fap
    from ..model.retarget import load_mapping

    written = []
    # A take without a frame (a HELLO alone) writes nothing.
    for k, take in enumerate(t for t in receiver.takes if t.frames):
        suffix = "" if k == 0 else f".take{k + 1}"
        stream = take.fap_stream(f"live {take.session:08x}")
        if fap is not None:
            path = Path(fap).with_name(Path(fap).stem + suffix + Path(fap).suffix)
            write_fap(path, stream)
            written.append(path)
        if usd is not None and stream.frame_count:
            from ..model.rig import load_rig

            rig = rig or load_rig()
            mapping = load_mapping("default")
            faps = stream.values[:, [n - 1 for n in FAP_NUMBERS]].astype(float)
            weights = mapping.apply(faps, FAP_NUMBERS).astype(np.float32)
            path = Path(usd).with_name(Path(usd).stem + suffix + Path(usd).suffix)
            write_usd(path, rig, Animation(mapping.names, weights, take.fps))
            written.append(path)
    return written
