"""The live link on loopback: bandwidth, end-to-end latency, and whether the tracker keeps up.

    python scripts/benchmark_live.py [--dev ../shared/data/dev] [--out out/bench]

A receiver in its own thread; the sender replays a clip at its frame rate (as a camera
would deliver it). Latency is from a frame's capture (before tracking) to its arrival at
the receiver; the first frames wait for the neutral calibration (the loop holds them) and
are reported apart. Tracking cost per frame (tracker + feedback loop + FAPs + sending) is
measured without pacing, one core. Targets: under 2 kbit/s, under one frame period
(40 ms at 25 fps), and keeping up with a 30 fps camera with headroom. Then the receiver under
hostile packets, each attack in a fresh process: its peak memory over an idle receiver's and
the files it would write (target: at most 64 MB over the take's own size). Writes
out/bench/live.md.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from liptrack.app.live import Receiver, receive, send  # noqa: E402
from liptrack.io.footage import open_footage, sample_clip  # noqa: E402


def session(video: Path, realtime: bool):
    receiver = Receiver()
    thread = threading.Thread(target=receive, args=(receiver,), kwargs={"idle": 1.0}, daemon=True)
    thread.start()
    stats = send(open_footage(video), ("127.0.0.1", receiver.port), realtime=realtime)
    thread.join(timeout=10)
    return stats, receiver


#: One attack on a receiver in this process; prints its peak memory growth (kB) and the
#: .fap bytes its takes would write.
HOSTILE = """
import resource, socket, sys, tempfile, time
from pathlib import Path
import numpy as np
from liptrack.app.live import Receiver, encode_fap, encode_hello, write_takes
attack = sys.argv[1]
receiver = Receiver(check=False)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
now = int(time.time() * 1e6)
rng = np.random.default_rng(0)
if attack == "jumps":  # frame numbers jumping by 2047 a packet after a HELLO
    packets = [encode_hello(9, 25.0, now)] + [encode_fap(9, (2047 * i) & 0xFFF, 0.0, {}) for i in range(1000)]
elif attack == "random frames":  # 100,000 random frame numbers
    packets = [encode_hello(9, 25.0, now)]
    packets += [encode_fap(9, int(f), 0.0, {3: 100.0}) for f in rng.integers(0, 4096, 100_000)]
elif attack == "hellos":  # 20,000 HELLOs of new sessions
    packets = [encode_hello(1000 + i, 25.0, now) for i in range(20_000)]
else:  # a HELLO starting the clock at 0
    packets = [encode_hello(9, 25.0, 0)] + [encode_fap(9, i, 0.0, {3: 1.0}) for i in range(1000)]
for k, packet in enumerate(packets):
    sock.sendto(packet, ("127.0.0.1", receiver.port))
    if k % 50 == 0:
        receiver.poll()
for _ in range(20):
    receiver.poll()
    time.sleep(0.01)
grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
with tempfile.TemporaryDirectory() as folder:
    written = write_takes(receiver, fap=Path(folder) / "take.fap")
    size = sum(Path(p).stat().st_size for p in written)
print("HOSTILE", len(packets), sum(receiver.dropped.values()), len(receiver.takes), grown, len(written), size)
"""
ATTACKS = ("jumps", "random frames", "hellos", "clock at 0")


def hostile() -> list[str]:
    import subprocess

    lines = [
        "",
        "## The receiver under hostile packets",
        "",
        "| attack | packets | dropped | takes | peak memory growth | files, bytes |",
        "|---|---|---|---|---|---|",
    ]
    for attack in ATTACKS:
        out = subprocess.run(
            [sys.executable, "-c", HOSTILE, attack], capture_output=True, text=True, check=True
        )
        fields = next(line for line in out.stdout.splitlines() if line.startswith("HOSTILE")).split()[1:]
        packets, dropped, takes, grown_kb, files, size = map(int, fields)
        lines.append(
            f"| {attack} | {packets:,} | {dropped:,} | {takes} | {grown_kb / 1024:.1f} MB "
            f"| {files}, {size:,} |"
        )
    lines += ["", "Target: at most 64 MB over the take's own size, whatever the packets."]
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dev", default=str(ROOT.parent / "shared" / "data" / "dev"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clips = [Path(args.dev) / "grid_bbaf2n.mpg", Path(args.dev) / "grid_lbax4n.mpg", sample_clip()]
    lines = [
        "# Live link on loopback",
        "",
        "| clip | fps | frames recorded | FAP stream | all bytes sent | ROI answers "
        "| latency median / p95 / max (after the neutral) | first frames (held for the neutral) "
        "| tracking ms p50 / p95 | max fps, one core |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for video in clips:
        if not video.exists():
            continue
        stats, receiver = session(video, realtime=True)
        take = receiver.take
        latency = np.array([take.latency_ms[f] for f in sorted(take.latency_ms)])
        # Frames held for the neutral are sent together once it is known: the latency of
        # the first ones is the hold; from then on each frame goes out as it is tracked.
        first_fast = int(np.argmax(latency < 40)) if (latency < 40).any() else len(latency)
        after = latency[first_fast:]
        fast_stats, _ = session(video, realtime=False)
        work = np.array(fast_stats["work_ms"])
        fps = open_footage(video).fps
        seconds = stats["frames"] / fps
        hello_rate = stats["bytes"] * 8 / seconds
        lines.append(
            f"| {video.name} | {fps:.2f} | {len(take.frames)}/{stats['frames']} | "
            f"{stats['fap_bit_rate'] / 1000:.2f} kbit/s | {hello_rate / 1000:.2f} kbit/s | "
            f"{stats['answered']} | "
            f"{np.median(after):.1f} / {np.percentile(after, 95):.1f} / {after.max():.1f} ms | "
            f"{first_fast} frames, up to {latency[:first_fast].max() if first_fast else 0:.0f} ms | "
            f"{np.median(work):.1f} / {np.percentile(work, 95):.1f} | {1000 / np.mean(work):.0f} |"
        )
    lines += [
        "",
        "Targets: stream under 2 kbit/s at 25 fps (the 9-byte FAP frame: 1.8 kbit/s; HELLO every 100 "
        "frames adds 0.07); latency under one frame period (40 ms at 25 fps) once the neutral is known; "
        "a 30 fps camera needs under 33 ms a frame on one core.",
        'The "with HELLO" column counts every byte the sender sent, ROI answers included.',
    ]
    lines += hostile()
    report = "\n".join(lines) + "\n"
    (out / "live.md").write_text(report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
