"""ASCII FAP 2.1 files: the layout fap-reference.md describes, round trips, malformed files."""

import numpy as np
import pytest

from liptrack.io.fapfile import FAP_COUNT, FapFileError, FapStream, read_fap, write_fap


def stream(frames=5, faps=(3, 4, 5, 51, 52), seed=0):
    rng = np.random.default_rng(seed)
    mask = np.zeros(FAP_COUNT, bool)
    mask[[k - 1 for k in faps]] = True
    values = np.zeros((frames, FAP_COUNT), np.int32)
    values[:, mask] = rng.integers(-600, 600, (frames, mask.sum()))
    return FapStream("my clip", 25.0, mask, values)


def test_round_trip_and_layout(tmp_path):
    s = stream()
    write_fap(tmp_path / "a.fap", s)
    lines = (tmp_path / "a.fap").read_text().splitlines()
    assert lines[0] == "2.1 my_clip 25 5"  # one-token name
    assert len(lines) == 1 + 2 * 5  # two lines per frame: its mask, then its values
    for f in range(5):
        mask, values = lines[1 + 2 * f].split(), lines[2 + 2 * f].split()
        assert len(mask) == 68 and set(mask) == {"0", "1"} and mask.count("1") == 5
        assert values[0] == str(f) and len(values) == 1 + 5
        assert all(t.lstrip("-").isdigit() for t in values)
    assert not any(line.startswith("#") for line in lines)
    back = read_fap(tmp_path / "a.fap")
    assert back.name == "my_clip" and back.fps == 25.0 and back.faps == [3, 4, 5, 51, 52]
    np.testing.assert_array_equal(back.values, s.values)


def test_viseme_and_expression_are_never_written(tmp_path):
    s = stream(faps=(1, 2, 3))
    s.values[:, 0] = 7
    write_fap(tmp_path / "a.fap", s)
    back = read_fap(tmp_path / "a.fap")
    assert back.faps == [3] and (back.values[:, :2] == 0).all()


def test_values_are_rounded_to_integers(tmp_path):
    s = stream(frames=1, faps=(3,))
    s.values = s.values.astype(float)
    s.values[0, 2] = 12.6
    write_fap(tmp_path / "a.fap", s)
    assert (tmp_path / "a.fap").read_text().splitlines()[2] == "0 13"
    assert read_fap(tmp_path / "a.fap").values[0, 2] == 13


def test_reads_a_file_in_the_reference_format(tmp_path):
    # As shipped with an open player: anger, 10 fps, 23 frames, FAPs 31-38 and 51-60 masked.
    mask = ["0"] * 68
    for k in list(range(31, 39)) + list(range(51, 61)):
        mask[k - 1] = "1"
    rows = [
        " ".join(mask) + " \n" + f"{f} " + " ".join(str((f * 7 + k) % 50 - 25) for k in range(18)) + "  "
        for f in range(23)
    ]
    text = "2.1 anger 10 23\n" + "\n".join(rows) + "\n"
    (tmp_path / "anger.fap").write_text("# made by hand\n" + text.replace("\n0 ", "\n\n0 ", 1))
    s = read_fap(tmp_path / "anger.fap")
    assert (s.name, s.fps, s.frame_count) == ("anger", 10.0, 23)
    assert s.faps == list(range(31, 39)) + list(range(51, 61))
    assert s.values[22, 30] == (22 * 7 + 0) % 50 - 25


MASK = " ".join(["1", "1", "1"] + ["0"] * 65)
M = MASK + "\n"
CASES = {
    "empty": ("", "empty file"),
    "short header": ("2.1 x 25\n", ":1: the header needs 4 tokens"),
    "version": ("3.0 x 25 1\n", ":1: unknown FAP file version"),
    "bad fps": ("2.1 x fast 1\n", ":1: frame rate must be a number"),
    "bad count": ("2.1 x 25 many\n", ":1: the frame count must be an integer"),
    "huge count": ("2.1 x 25 999999999999\n", ":1: the frame count 999999999999 is out of range"),
    "no frames": ("2.1 x 25 1\n", "the header says 1 frames, the file has 0"),
    "short mask": ("2.1 x 25 1\n1 0 1\n0 1\n", ":2: frame 0's mask needs 68 tokens, got 3"),
    "69 mask": ("2.1 x 25 1\n" + MASK + " 0\n0 1 2 3\n", ":2: frame 0's mask needs 68 tokens, got 69"),
    "mask token": ("2.1 x 25 1\n" + MASK.replace("1", "2", 1) + "\n", ":2: mask tokens must be 0 or 1"),
    "values missing": ("2.1 x 25 1\n" + M, "ends after frame 0's mask"),
    "too few": ("2.1 x 25 1\n" + M + "0 1 2\n", ":3: frame 0 has 2 values, its mask asks for 3"),
    "too many": ("2.1 x 25 1\n" + M + "0 1 2 3 4\n", ":3: frame 0 has 4 values"),
    "float": ("2.1 x 25 1\n" + M + "0 1 2.5 3\n", ":3: FAP 2 must be an integer, got '2.5'"),
    "order": ("2.1 x 25 2\n" + M + "0 1 2 3\n" + M + "2 1 2 3\n", ":5: frame number 2 out of order"),
    "one mask only": ("2.1 x 25 2\n" + M + "0 1 2 3\n1 1 2 3\n", ":4: frame 1's mask needs 68 tokens, got 4"),
    "fewer frames": ("2.1 x 25 3\n" + M + "0 1 2 3\n", "the header says 3 frames, the file has 1"),
    "more frames": (
        "2.1 x 25 1\n" + M + "0 1 2 3\n" + M + "1 1 2 3\n",
        ":4: more frames than the header's 1",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_files_give_line_numbered_errors(tmp_path, case):
    text, message = CASES[case]
    path = tmp_path / "bad.fap"
    path.write_text(text)
    with pytest.raises(FapFileError) as info:
        read_fap(path)
    assert str(path) in str(info.value) and message in str(info.value)


def test_the_mask_may_change_from_frame_to_frame(tmp_path):
    other = " ".join(["0", "0", "1"] + ["0"] * 65)
    (tmp_path / "m.fap").write_text("2.1 x 25 2\n" + M + "0 5 6 7\n" + other + "\n1 9\n")
    s = read_fap(tmp_path / "m.fap")
    assert (
        s.faps == [1, 2, 3]
        and s.values[0, :3].tolist() == [5, 6, 7]
        and s.values[1, :3].tolist() == [0, 0, 9]
    )


def test_garbage_never_crashes(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(50):
        path = tmp_path / f"g{i}.fap"
        path.write_bytes(rng.integers(0, 256, rng.integers(0, 400)).astype(np.uint8).tobytes())
        with pytest.raises(FapFileError):
            read_fap(path)
    with pytest.raises(FapFileError, match="no such file"):
        read_fap(tmp_path / "missing.fap")
