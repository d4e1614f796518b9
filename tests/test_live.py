"""The live link on loopback, deterministic from a video file: the wire format, frames sent
equal frames recorded, loss / reordering / duplicates, restarts, a slow receiver, and the
ROI round trip."""

import socket
import threading

import numpy as np
import pytest

from liptrack.app.live import (
    FAP_BYTES,
    FAP_ORDER,
    STEPS,
    Receiver,
    Sender,
    decode_answer,
    decode_fap,
    decode_hello,
    decode_roi,
    encode_answer,
    encode_fap,
    encode_hello,
    encode_roi,
    write_takes,
)
from liptrack.io.fapfile import read_fap
from liptrack.io.footage import open_footage
from liptrack.model.faps import FAP_NUMBERS


def test_wire_format_round_trips():
    faps = {4: -37.0, 5: 120.0, 51: -10.0, 52: -410.0, 53: 95.0, 54: -140.0, 59: 31.0, 60: -1000.0}
    packet = encode_fap(11, 5000, -17.0, faps)
    assert len(packet) == FAP_BYTES == 9  # 72 bits: 1,800 bit/s at 25 fps
    session, frame, offset, values = decode_fap(packet)
    assert (session, frame) == (11, 5000 % 4096) and abs(offset - -17.0) <= 1.0  # 2 ms units
    for n in FAP_ORDER:
        expected = np.clip(faps[n], -32 * STEPS[n], 31 * STEPS[n])
        assert abs(values[n] - expected) <= STEPS[n] / 2
    # The FAPs not on the wire follow from those that are.
    assert values[3] == -values[52] and values[6] == values[53] and values[13] == values[60]
    assert sorted(values) == sorted(FAP_NUMBERS)
    assert decode_hello(encode_hello(7, 25.0, 123456789))[0] == 7
    assert decode_roi(encode_roi(7, 42, ["outer_lower", "inner_lower"])) == (
        7,
        42,
        ["outer_lower", "inner_lower"],
    )
    session, frame, points, values = decode_answer(
        encode_answer(7, 42, [("outer_lower", "replaced", 10.5, 20.25)], faps)
    )
    assert (session, frame, points) == (7, 42, [("outer_lower", "replaced", 10.5, 20.25)]) and values[
        52
    ] == -410


class LossyChannel:
    """A UDP relay between sender and receiver that drops, swaps and repeats packets
    (seeded: the same on every run), and relays the receiver's ROI requests back."""

    def __init__(self, target_port: int, drop=0.1, swap=0.1, repeat=0.05, seed=0):
        self.rng = np.random.default_rng(seed)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.05)
        self.port = self.socket.getsockname()[1]
        self.target = ("127.0.0.1", target_port)
        self.drop, self.swap, self.repeat = drop, swap, repeat
        self.dropped: list[bytes] = []
        self.held = None
        self.sender = None
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while self.running:
            try:
                packet, address = self.socket.recvfrom(2048)
            except TimeoutError:
                continue
            if address == self.target:  # the receiver's ROI request: back to the sender
                self.socket.sendto(packet, self.sender)
                continue
            self.sender = address
            if len(packet) == FAP_BYTES and self.rng.random() < self.drop:
                self.dropped.append(packet)
                continue
            if len(packet) == FAP_BYTES and self.held is None and self.rng.random() < self.swap:
                self.held = packet  # goes out after the next one
                continue
            self.socket.sendto(packet, self.target)
            if len(packet) == FAP_BYTES and self.rng.random() < self.repeat:
                self.socket.sendto(packet, self.target)
            if self.held is not None:
                self.socket.sendto(self.held, self.target)
                self.held = None

    def close(self):
        self.running = False
        self.thread.join()


def _stream(video, port, limit=0, receiver=None, every=1, **loop):
    footage = open_footage(video)
    sender = Sender(("127.0.0.1", port), footage.fps, footage.width, footage.height, keep=1000, **loop)
    sent = {}
    for frame in footage:
        if limit and frame.index >= limit:
            break
        sender.push(frame.image, frame.index)
        if receiver is not None and frame.index % every == 0:
            receiver.poll()
    sender.finish()
    for f, held in sender.held.items():
        sent[f] = held.faps
    return sender, sent


def _drain(receiver, sender=None, rounds=40):
    import time

    for _ in range(rounds):
        receiver.poll()
        if sender is not None:
            sender.poll()
        time.sleep(0.005)


def _quantised(faps):
    return decode_fap(encode_fap(0, 0, 0, faps))[3]


def test_frames_sent_are_the_frames_recorded(carphone, tmp_path):
    receiver = Receiver(check=False)
    sender, sent = _stream(carphone, receiver.port, receiver=receiver)
    _drain(receiver)
    take = receiver.take
    assert len(receiver.takes) == 1 and take.session == sender.session
    assert sorted(take.frames) == list(range(120)) and take.duplicates == 0
    for f, faps in sent.items():
        assert take.frames[f] == _quantised(faps), f
    assert sender.answered == 0  # nothing was asked: the receiver does not check
    written = write_takes(receiver, fap=tmp_path / "take.fap", usd=tmp_path / "take.usdc")
    stream = read_fap(written[0])
    assert stream.frame_count == 120 and stream.values[60, 2] == take.frames[60][3]
    assert written[1].exists()


def test_loss_reordering_and_duplicates(carphone):
    receiver = Receiver(check=False)
    channel = LossyChannel(receiver.port)
    try:
        sender, sent = _stream(carphone, channel.port, receiver=receiver)
        _drain(receiver)
    finally:
        channel.close()
    take = receiver.take
    lost = {decode_fap(p)[1] for p in channel.dropped}
    assert lost and take.duplicates > 0
    assert set(take.frames) == set(range(120)) - lost  # every frame that arrived, none other
    for f in take.frames:
        assert take.frames[f] == _quantised(sent[f])  # in its own slot, despite the reordering


def test_sender_restart_starts_a_new_take_and_a_late_receiver_catches_up(carphone):
    receiver = Receiver(check=False)
    _stream(carphone, receiver.port, limit=30, receiver=receiver)
    _stream(carphone, receiver.port, limit=30, receiver=receiver)
    _drain(receiver)
    assert len(receiver.takes) == 2 and all(len(t.frames) == 30 for t in receiver.takes)
    # A receiver that starts late gets the stream from the next HELLO on; packets before it
    # wait in a bounded queue rather than being read with the wrong session.
    late = Receiver(check=False, queue=8)
    footage = open_footage(carphone)
    sender = Sender(("127.0.0.1", late.port), footage.fps, footage.width, footage.height)
    sender.sent = 1  # as if the HELLO had gone out before this receiver was listening
    for frame in footage:
        if frame.index >= 20:
            break
        sender.push(frame.image, frame.index)
    sender.finish()
    late.poll()
    assert late.take is None and len(late.pending) == 8  # no HELLO yet: held, bounded
    sender.announce()
    _drain(late)
    assert late.take is not None and len(late.take.frames) == 8  # the newest that were held


def test_slow_receiver_shows_the_newest_and_records_all(carphone):
    receiver = Receiver(check=False)
    sender, sent = _stream(carphone, receiver.port, receiver=None)  # it reads only at the end
    receiver.poll(budget=10_000)
    _drain(receiver)
    assert receiver.newest[0] == 119  # the one to show
    assert len(receiver.take.frames) == 120  # the socket kept every packet for the recording


def test_roi_round_trip_changes_the_corrected_points(carphone):
    receiver = Receiver(check=True)
    sender, _ = _stream(carphone, receiver.port, receiver=receiver)
    _drain(receiver, sender, rounds=100)
    take = receiver.take
    assert receiver.requested and sender.answered == len(take.corrected) > 0
    changed = 0
    for frame, points in take.corrected.items():
        held = sender.held[frame]
        for name, action, x, y in points:
            assert action in ("kept", "resegmented", "replaced")
            assert (x, y) == pytest.approx(held.result.points[name], abs=1e-3)
            changed += action != "kept"
    assert changed > 0  # re-processing moved points


@pytest.mark.parametrize(
    "args, message",
    [
        (["live"], "--camera N or --video FILE"),
        (["live", "--video", "/no/such.mp4"], "no such file"),
        (["live", "--camera", "57", "--frames", "1"], "camera 57: cannot be opened"),
        (["live", "--video", "x.mp4", "--to", "host:port"], "expected HOST:PORT"),
        (["receive", "--out", "/no/such/dir/take.fap"], "does not exist"),
    ],
)
def test_live_commands_fail_in_one_line(args, message, capsys):
    from liptrack.app.cli import main

    assert main(args) != 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("liptrack: ") and message in lines[0], lines


def test_a_late_receiver_numbers_frames_by_the_stream_clock():
    from liptrack.app.live import Take

    take = Take(session=1, fps=25.0, start_us=0)
    # Frame 5000 arrives (5000 mod 4096 = 904 on the wire) 200 s into the stream.
    assert take.unwrap(904, arrived=200.0) == 5000
    take.highest = 5000
    assert take.unwrap(5001 & 0xFFF) == 5001 and take.unwrap(4095) == 4095  # a late one from before


def test_occluded_points_travel_and_hold_their_faps(carphone):
    """An ANSWER carries the loop's "occluded" action, and the streamed FAPs of points the
    loop holds as occluded stay where they were (the filter sees no new measurement)."""
    from liptrack.analysis.tracker import Tracker
    from liptrack.app.live import Animator
    from liptrack.model.calibration import calibrate

    points = [("inner_upper", "occluded", 10.5, 20.25)]
    assert decode_answer(encode_answer(7, 42, points, {}))[2] == points
    footage = open_footage(carphone)
    tracker = Tracker(fps=footage.fps)
    results = [tracker.track(f.image, f.index, f.time) for f in footage]
    calibration = calibrate(results[:20])
    animator = Animator(footage.fps)
    for r in results[:40]:
        animator(r, calibration)
    before = dict(animator.last)
    hidden = results[40]
    hidden.points["outer_lower"] = (hidden.points["outer_lower"][0], hidden.points["outer_lower"][1] + 8)
    hidden.occluded = ("outer_lower", "inner_lower")
    after, raw = animator(hidden, calibration)
    assert raw[52] < before[52] - 100  # the held point would open the jaw a lot ...
    assert abs(after[52] - before[52]) < 10  # ... but its FAP holds (the filter coasting a little)


# -- a hostile network -------------------------------------------------------------------


def _udp():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _hello_now(session: int, fps: float = 25.0) -> bytes:
    import time

    return encode_hello(session, fps, int(time.time() * 1e6))


def _deliver(receiver, sock, packets, port=None):
    for packet in packets:
        sock.sendto(packet, ("127.0.0.1", port or receiver.port))
        if len(packets) > 200:
            receiver.poll()
    _drain(receiver, rounds=10)


def test_the_wire_decoders_refuse_garbage_with_a_protocol_error():
    """A seeded corpus of truncated, padded and random packets: each decoder answers or
    raises ProtocolError, never anything else."""
    from liptrack.app.live import ANSWER, HELLO, ROI, ProtocolError

    rng = np.random.default_rng(7)
    valid = [
        _hello_now(5),
        encode_roi(5, 9, ["corner_left"]),
        encode_answer(5, 9, [("outer_lower", "replaced", 1.0, 2.0)], {52: -100}),
        encode_fap(5, 9, 0.0, {52: -100}),
    ]
    corpus = []
    for packet in valid:
        corpus += [packet[:n] for n in range(len(packet))] + [packet + b"\0", packet + bytes(40)]
        for _ in range(200):
            flipped = bytearray(packet)
            flipped[rng.integers(len(packet))] ^= 1 << int(rng.integers(8))
            corpus.append(bytes(flipped))
    for _ in range(2000):
        magic = [HELLO, ROI, ANSWER, b""][rng.integers(4)]
        corpus.append(magic + rng.bytes(int(rng.integers(0, 60))))
    answered = 0
    for packet in corpus:
        for decode in (decode_hello, decode_roi, decode_answer, decode_fap):
            try:
                decode(packet)
                answered += 1
            except ProtocolError:
                pass
    assert answered > 100  # the valid ones and many flipped values still decode


def test_the_receiver_survives_anything_and_counts_what_it_drops(tmp_path):
    from liptrack.app.live import ANSWER, HELLO, MAX_TAKES, ROI

    receiver = Receiver(check=True)
    attacker = _udp()
    rng = np.random.default_rng(11)
    packets = [b"LTH1", _hello_now(3)[:30], b"LTA1abc", encode_roi(3, 1, ["corner_left"]), b""]
    packets += [encode_hello(1, 0.0, 0), encode_hello(2, float("inf"), 0), encode_hello(4, 25.0, 0)]
    packets += [
        [HELLO, ROI, ANSWER, b"LTX1"][rng.integers(4)] + rng.bytes(int(rng.integers(60))) for _ in range(500)
    ]
    _deliver(receiver, attacker, packets)
    assert receiver.received == len(packets) and sum(receiver.dropped.values()) >= len(packets) - 30
    assert len(receiver.takes) <= MAX_TAKES
    # 20,000 HELLOs: at most MAX_TAKES takes, and takes without frames write nothing.
    flooded = Receiver(check=False)
    _deliver(flooded, attacker, [_hello_now(1000 + i) for i in range(20_000)])
    assert len(flooded.takes) == MAX_TAKES and flooded.dropped
    assert write_takes(flooded, fap=tmp_path / "take.fap") == [] and not list(tmp_path.iterdir())


def test_frame_numbers_cannot_make_the_receiver_allocate():
    """Frame numbers jumping by 2047 a packet (the most a 12-bit number can say) after a
    HELLO: refused beyond what the stream's clock allows, the take stays small."""
    receiver = Receiver(check=False)
    sender = _udp()
    packets = [_hello_now(9)] + [encode_fap(9, (2047 * i) & 0xFFF, 0.0, {}) for i in range(1000)]
    _deliver(receiver, sender, packets)
    take = receiver.take
    assert take is not None and take.fap_stream("x").frame_count < 300
    assert sum(n for why, n in receiver.dropped.items() if "far ahead" in why) > 900


def test_a_take_belongs_to_its_sender(carphone):
    """Another host cannot hijack a live take: its HELLOs (one per 4-bit session nibble),
    frames and answers do not enter the real sender's take, and the receiver's ROI requests
    go to the real sender only."""
    receiver = Receiver(check=True)
    sender, sent = _stream(carphone, receiver.port, limit=40, receiver=receiver)
    _drain(receiver, sender)
    real = receiver.take
    frames_before = dict(real.frames)
    forger = _udp()
    forger.settimeout(0.05)
    forged = [_hello_now((sender.session & ~0xF) | k) for k in range(16)]
    forged += [encode_fap(sender.session, f, 0.0, {4: 500, 51: -500}) for f in range(40)]
    forged += [
        encode_answer(sender.session, f, [("outer_lower", "replaced", 0.0, 0.0)], {52: -800})
        for f in range(40)
    ]
    _deliver(receiver, forger, forged)
    assert real.frames == frames_before and real.address == sender.socket.getsockname()
    # The forger's frames (inconsistent on purpose) are in its own takes, and the ROI requests
    # they prompted went to the forger itself, never to the real sender's address.
    assert all(t.address == forger.getsockname() for t in receiver.takes if t is not real)
    # Answers from a host that was asked nothing are dropped.
    stranger = _udp()
    answers = [
        encode_answer(sender.session, f, [("outer_lower", "replaced", 0.0, 0.0)], {52: -800})
        for f in range(40)
    ]
    refused_before = receiver.dropped["an ANSWER to no request of this receiver"]
    _deliver(receiver, stranger, answers)
    assert real.frames == frames_before
    assert receiver.dropped["an ANSWER to no request of this receiver"] - refused_before == 40


def test_the_sender_survives_bad_requests_and_answers_only_its_receiver(carphone):
    from liptrack.app.live import ROI_RATE

    receiver = Receiver(check=False)
    sender, _ = _stream(carphone, receiver.port, limit=40, receiver=receiver)
    assert sender.loop.feedback is not None
    # From the receiver's own socket: garbage, then a flood of valid requests.
    receiver.socket.sendto(b"LTR1", sender.socket.getsockname())
    for _ in range(200):
        receiver.socket.sendto(encode_roi(sender.session, 30, ["outer_lower"]), sender.socket.getsockname())
    # From a third party: never answered (the sender's socket takes only its receiver's).
    third = _udp()
    for _ in range(50):
        third.sendto(encode_roi(sender.session, 31, ["outer_lower"]), sender.socket.getsockname())
    sender.poll(budget=1000)
    assert 0 < sender.answered <= ROI_RATE
    assert sender.dropped["ROI requests beyond the rate"] >= 200 - ROI_RATE - 1


@pytest.mark.parametrize(
    "args, message",
    [
        (["receive", "--port", "99999"], "the port must be 0..65535"),
        (["live", "--video", "x.mp4", "--to", "127.0.0.1:99999"], "the port must be 1..65535"),
        (["live", "--video", "x.mp4", "--to", "127.0.0.1:0"], "the port must be 1..65535"),
        (["live", "--video", "x.mp4", "--to", "no-such-host.invalid:9817"], "cannot be resolved"),
    ],
)
def test_bad_addresses_fail_in_one_line(args, message, capsys):
    from liptrack.app.cli import main

    assert main(args) != 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("liptrack: ") and message in lines[0], lines
