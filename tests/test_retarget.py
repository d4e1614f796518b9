"""Mapping tables: FAPs to the default rig's keys and to ARKit-style names, gains, errors."""

import json

import pytest

from liptrack.model.faps import FAP_NUMBERS
from liptrack.model.retarget import Mapping, MappingError, load_mapping
from liptrack.model.rig import load_rig

ARKIT = [
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
]


def zero(**faps):
    out = {n: 0.0 for n in FAP_NUMBERS}
    out.update({int(k[1:]): v for k, v in faps.items()})
    return out


def test_default_table_drives_every_key_of_the_default_rig():
    table, rig = load_mapping("default"), load_rig()
    assert set(table.names) == set(rig.shape_names)
    w = table.weights(zero(f3=512.0, f52=-512.0, f5=-512.0))
    # The jaw carries the lower lip: only the jaw key moves.
    assert w["fap03_open_jaw"] == pytest.approx(0.5)
    assert all(v == pytest.approx(0.0, abs=1e-12) for k, v in w.items() if k != "fap03_open_jaw")
    w = table.weights(zero(f59=256.0, f12=256.0, f53=-128.0, f6=-128.0))
    assert w["fap59_raise_l_cornerlip_o_pos"] == pytest.approx(0.5)
    assert w["fap53_stretch_l_cornerlip_o_neg"] == pytest.approx(0.25)
    assert w["fap12_raise_l_cornerlip_pos"] == pytest.approx(0.0, abs=1e-12)
    assert w["fap06_stretch_l_cornerlip_neg"] == pytest.approx(0.0, abs=1e-12)
    assert min(w.values()) >= 0.0  # one key per direction, never a negative weight


def test_arkit_table():
    table = load_mapping("arkit")
    assert table.names == ARKIT
    open_mouth = table.weights(zero(f3=600.0, f52=-600.0, f5=-600.0))
    assert open_mouth["jawOpen"] == pytest.approx(0.75)
    # Keys at rest are written as exactly 0 (ZERO_WEIGHT), whatever the machine's sums give.
    assert open_mouth["mouthLowerDownLeft"] == 0.0
    smile = table.weights(zero(f59=300.0, f60=300.0, f53=100.0, f54=100.0))
    assert smile["mouthSmileLeft"] > 0.9 and smile["mouthSmileRight"] > 0.9 and smile["mouthPucker"] == 0.0
    assert max(table.weights(zero(f3=5000.0)).values()) <= 1.0  # clamped


def test_gain_and_offset(tmp_path):
    table = load_mapping("arkit").with_gain({"jawOpen": 2.0})
    assert table.weights(zero(f3=200.0))["jawOpen"] == pytest.approx(0.5)
    doc = {
        "format": "liptrack.mapping/1",
        "name": "mine",
        "channels": {"Open": {"faps": {"3": 0.001}, "gain": 0.5, "offset": 0.1, "min": 0, "max": 2}},
    }
    (tmp_path / "m.json").write_text(json.dumps(doc))
    mine = load_mapping(tmp_path / "m.json")
    assert isinstance(mine, Mapping) and mine.weights(zero(f3=1000.0))["Open"] == pytest.approx(0.6)
    with pytest.raises(MappingError, match="no channels named"):
        table.with_gain({"nope": 1.0})


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "not a readable mapping table"),
        ('{"format": "other"}', "not a liptrack.mapping/1 table"),
        (
            '{"format": "liptrack.mapping/1", "channels": {"a": {"faps": {"x": 1}}}}',
            "channel 'a' is malformed",
        ),
    ],
)
def test_bad_tables(tmp_path, text, message):
    (tmp_path / "bad.json").write_text(text)
    with pytest.raises(MappingError, match=message):
        load_mapping(tmp_path / "bad.json")
    with pytest.raises(MappingError, match="no such mapping table"):
        load_mapping(tmp_path / "missing.json")
