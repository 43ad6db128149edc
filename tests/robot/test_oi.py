"""The Open Interface's bytes against the specs' tables, and the stream parser under fuzzing.

The expected tables below are transcribed from iRobot's "Create Open Interface (OI)
Specification" (2006) and "Create 2 Open Interface (OI) Specification based on the Roomba 600"
(2016), section "Sensor Packets": id -> (data bytes, signed).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.robot import oi

# (data bytes, signed), from the specs' packet descriptions
SPEC_COMMON = {
    7: (1, False), 8: (1, False), 9: (1, False), 10: (1, False), 11: (1, False),
    12: (1, False), 13: (1, False), 14: (1, False), 15: (1, False), 16: (1, False),
    17: (1, False), 18: (1, False), 19: (2, True), 20: (2, True), 21: (1, False),
    22: (2, False), 23: (2, True), 24: (1, True), 25: (2, False), 26: (2, False),
    27: (2, False), 28: (2, False), 29: (2, False), 30: (2, False), 31: (2, False),
    32: (1, False), 33: (2, False), 34: (1, False), 35: (1, False), 36: (1, False),
    37: (1, False), 38: (1, False), 39: (2, True), 40: (2, True), 41: (2, True),
    42: (2, True),
}  # fmt: skip
SPEC_CREATE2_EXTRA = {
    43: (2, True), 44: (2, True), 45: (1, False), 46: (2, False), 47: (2, False),
    48: (2, False), 49: (2, False), 50: (2, False), 51: (2, False), 52: (1, False),
    53: (1, False), 54: (2, True), 55: (2, True), 56: (2, True), 57: (2, True), 58: (1, False),
}  # fmt: skip
SPEC = {"create1": SPEC_COMMON, "create2": {**SPEC_COMMON, **SPEC_CREATE2_EXTRA}}
UNITS = {19: "mm", 20: "deg", 22: "mV", 23: "mA", 24: "degC", 25: "mAh", 26: "mAh"}


# --- the packet table ---------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["create1", "create2"])
def test_packet_table_matches_the_spec(model):
    m = oi.MODELS[model]
    assert m.packets == tuple(sorted(SPEC[model]))
    for id_, (size, signed) in SPEC[model].items():
        p = oi.packet(id_, m)
        assert (p.id, p.size, p.signed) == (id_, size, signed), id_
        assert oi.PACKETS[id_].size == size and oi.PACKETS[id_].signed == signed
    for id_, unit in UNITS.items():
        assert oi.packet(id_, model).unit == unit


def test_models_match_the_simulated_bodies():
    from curio.envs import create

    for name, body in (("create1", create.CREATE), ("create2", create.CREATE2)):
        m = oi.MODELS[name]
        assert (m.baud, m.wheel_base, m.max_speed) == (body.baud, body.wheel_base, body.max_speed)
    assert oi.MODELS["create1"].baud == 57600 and oi.MODELS["create2"].baud == 115200
    base = (7, 8, 9, 10, 11, 12, 19, 20, 21, 22, 23, 24, 25, 26, 35, 41, 42)
    assert oi.MODELS["create1"].stream_ids == base
    assert oi.MODELS["create2"].stream_ids == (*base, 43, 44)


def test_packets_missing_from_a_model_are_refused():
    with pytest.raises(ValueError, match="no sensor packet 43 on the create1"):
        oi.packet(43, "create1")
    with pytest.raises(ValueError, match="group packets"):
        oi.packet(6)
    with pytest.raises(ValueError, match="unknown Create model"):
        oi.packet(7, "roomba")
    # ids whose meaning differs keep their size but get the model's name
    assert oi.packet(15, "create1").name == "unused_15"
    assert oi.packet(15, "create2").name == "dirt_detect"


@pytest.mark.parametrize("id_", sorted(SPEC["create2"]))
def test_every_packet_encodes_and_decodes_its_whole_range(id_):
    size, signed = SPEC["create2"][id_]
    p = oi.packet(id_)
    low, high = (
        (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, 256**size - 1)
    )
    assert (p.low, p.high) == (low, high)
    for value in {low, high, 0, 1, (low + high) // 2}:
        data = p.encode(value)
        assert len(data) == size
        assert data == value.to_bytes(size, "big", signed=signed)  # high byte first
        assert p.decode(data) == value
    for bad in (low - 1, high + 1):
        with pytest.raises(ValueError, match=f"packet {id_}"):
            p.encode(bad)


def test_signed_packets_read_as_the_spec_says():
    assert oi.packet(23).decode(b"\xff\x6a") == -150  # current: negative while discharging
    assert oi.packet(23).decode(b"\x80\x00") == -32768
    assert oi.packet(23).decode(b"\x7f\xff") == 32767
    assert oi.packet(24).decode(b"\xff") == -1  # temperature is a signed byte
    assert oi.packet(19).decode(b"\xff\xfe") == -2  # distance and angle: signed 16 bit
    assert oi.packet(20).decode(b"\x00\x5a") == 90
    assert oi.packet(22).decode(b"\xff\xff") == 65535  # voltage is unsigned
    assert oi.packet(7).decode(b"\x1f") == 31


# --- commands -----------------------------------------------------------------------------------


def test_mode_commands():
    assert oi.start() == b"\x80" == oi.passive()
    assert oi.safe() == b"\x83"
    assert oi.full() == b"\x84"
    assert oi.stop() == b"\xad" == oi.stop("create2") == oi.stop(oi.MODELS["create2"])
    with pytest.raises(ValueError, match="Create 2 only"):
        oi.stop("create1")


def test_drive_direct_bytes():
    assert oi.drive_direct(200, -200) == bytes([145, 0x00, 0xC8, 0xFF, 0x38])
    assert oi.drive_direct(-500, 500) == bytes([145, 0xFE, 0x0C, 0x01, 0xF4])
    assert oi.drive_direct(0, 0) == bytes([145, 0, 0, 0, 0])
    assert oi.drive_direct(200.0, np.int16(-1)) == bytes([145, 0x00, 0xC8, 0xFF, 0xFF])
    for bad in ((501, 0), (0, -501), (1.5, 0), (True, 0), (float("nan"), 0), ("1", 0)):
        with pytest.raises(ValueError, match="Drive Direct"):
            oi.drive_direct(*bad)


def test_drive_direct_mps_sends_right_first_clips_and_rounds():
    # the agent's command is [left, right]; the bytes are right first
    assert oi.drive_direct_mps(-0.2, 0.2) == oi.drive_direct(200, -200)
    assert oi.drive_direct_mps(np.float32(0.2), np.float32(0.2)) == oi.drive_direct(200, 200)
    assert oi.drive_direct_mps(0.9, -7.0) == oi.drive_direct(-500, 500)  # clipped to ±0.5 m/s
    assert oi.mps_to_mm_s(0.0005) == 1 and oi.mps_to_mm_s(-0.0005) == -1  # ties away from 0
    assert oi.mps_to_mm_s(0.0004) == 0 and oi.mps_to_mm_s(-0.2346) == -235
    with pytest.raises(ValueError, match="finite"):
        oi.drive_direct_mps(float("nan"), 0.0)
    with pytest.raises(ValueError, match="finite"):
        oi.drive_direct_mps(0.0, float("inf"))


def test_stream_and_query_commands():
    assert oi.stream([7, 19, 23]) == bytes([148, 3, 7, 19, 23])
    assert oi.query_list([22, 23]) == bytes([149, 2, 22, 23])
    assert oi.sensors(35) == bytes([142, 35])
    assert oi.pause_resume_stream(False) == bytes([150, 0])
    assert oi.pause_resume_stream(True) == bytes([150, 1])
    for bad in ([], [7, 7], [7, 0], [200]):
        with pytest.raises(ValueError):
            oi.stream(bad)
    with pytest.raises(ValueError, match="bool"):
        oi.pause_resume_stream(1)


@pytest.mark.parametrize("model", ["create1", "create2"])
def test_command_length_reads_every_encoder_whole(model):
    commands = [
        oi.start(),
        oi.safe(),
        oi.full(),
        oi.drive_direct(-123, 456),
        oi.stream(oi.MODELS[model].stream_ids),
        oi.query_list([7, 8, 9]),
        oi.sensors(7),
        oi.pause_resume_stream(True),
    ]
    if model == "create2":
        commands.append(oi.stop(model))
    for cmd in commands:
        assert oi.command_length(model, cmd) == len(cmd)
        assert oi.command_length(model, cmd[:1]) in (len(cmd), None)
    assert oi.command_length(model, b"\x00") == 0  # not an opcode: ignored
    assert oi.command_length("create1", b"\xad") == 0  # no Stop on the Create 1
    assert oi.command_length(model, bytes([140, 0, 2, 60, 8, 62, 8])) == 7  # Song, 2 notes


# --- frames and the stream's byte budget --------------------------------------------------------


def _spec_frame_bytes(ids, model="create2"):
    return 3 + sum(1 + SPEC[model][i][0] for i in ids)


def test_frame_bytes_and_the_15ms_budget():
    c1, c2 = oi.MODELS["create1"], oi.MODELS["create2"]
    assert oi.frame_bytes(c1.stream_ids) == _spec_frame_bytes(c1.stream_ids) == 45
    assert oi.frame_bytes(c2.stream_ids) == _spec_frame_bytes(c2.stream_ids) == 51
    assert oi.stream_capacity(57600) == 86  # 57600 / 10 bits · 15 ms = 86.4 bytes
    assert oi.stream_capacity(115200) == 172
    assert oi.check_stream_budget(c1.stream_ids, c1.baud) == 45
    assert oi.check_stream_budget(c2.stream_ids, c2.baud) == 51
    # every Create 1 packet (7–42) is 91 bytes a frame: too many at 57600, fine at 115200
    every = list(range(7, 43))
    assert oi.frame_bytes(every) == _spec_frame_bytes(every) == 91
    with pytest.raises(ValueError, match=r"91 bytes.*57600 baud carries at most 86"):
        oi.check_stream_budget(every, 57600)
    assert oi.check_stream_budget(every, 115200) == 91
    assert oi.check_stream_budget(list(range(7, 59)), 115200) == 135  # all of the Create 2's


def test_encode_frame_layout_and_checksum():
    frame = oi.encode_frame({7: 3, 19: -2, 23: -1500}, [7, 19, 23])
    assert frame[:2] == bytes([19, 8])
    assert frame[2:-1] == bytes([7, 3, 19, 0xFF, 0xFE, 23, 0xFA, 0x24])
    assert sum(frame) % 256 == 0
    assert oi.decode_frame(frame, [7, 19, 23]) == {7: 3, 19: -2, 23: -1500}
    assert oi.decode_frame(frame[:-1] + bytes([frame[-1] ^ 1]), [7, 19, 23]) is None
    with pytest.raises(ValueError, match="no value for packets \\[23\\]"):
        oi.encode_frame({7: 0, 19: 0}, [7, 19, 23])
    with pytest.raises(ValueError, match="packet 24"):
        oi.encode_frame({24: 128}, [24])


# --- the parser ---------------------------------------------------------------------------------

IDS = oi.MODELS["create2"].stream_ids
SMALL_IDS = (7, 19, 23)


def test_parser_checks_the_length_byte_against_the_requested_packets():
    parser = oi.StreamParser([7, 19])
    other = oi.encode_frame({7: 1, 19: 5, 23: 0}, [7, 19, 23])  # valid checksum, other packets
    mine = oi.encode_frame({7: 1, 19: 5}, [7, 19])
    assert parser.feed(other + mine) == [{7: 1, 19: 5}]
    assert parser.bad_frames >= 1
    reordered = oi.encode_frame({7: 1, 19: 5}, [19, 7])  # same length, ids out of order
    assert parser.feed(reordered) == []


def test_parser_rescans_after_a_false_header_that_overlaps_a_real_frame():
    # a 19 followed by the right length byte just before a real frame: the candidate spans the
    # real frame's first bytes; a parser that skips the rejected bytes (libcreate's) loses it
    frame = oi.encode_frame({7: 0, 19: 19, 23: 19}, SMALL_IDS)
    noise = bytes([19, frame[1]])
    parser = oi.StreamParser(SMALL_IDS)
    assert parser.feed(noise + frame + frame) == [{7: 0, 19: 19, 23: 19}] * 2
    assert parser.bad_frames == 1 and parser.skipped_bytes == 2


def test_parser_recovers_after_a_dropped_byte_and_a_bad_checksum():
    values = [{7: i % 4, 19: 100 * i, 23: -150 - i} for i in range(4)]
    frames = [oi.encode_frame(v, SMALL_IDS) for v in values]
    dropped = frames[0][:4] + frames[0][5:]
    corrupt = frames[1][:-1] + bytes([frames[1][-1] ^ 0x55])
    parser = oi.StreamParser(SMALL_IDS)
    assert parser.feed(dropped + corrupt + frames[2] + frames[3]) == values[2:]
    assert parser.bad_frames >= 2


def _reference_scan(data: bytes, ids) -> list[dict[int, int]]:
    """Brute force: try a whole frame at every position; after one is found, go on after it."""
    size, out, i = oi.frame_bytes(ids), [], 0
    while i + size <= len(data):
        values = oi.decode_frame(data[i : i + size], ids)
        if values is None:
            i += 1
        else:
            out.append(values)
            i += size
    return out


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    cuts = sorted({c % (len(data) + 1) for c in cuts})
    bounds = [0, *cuts, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(bounds)]


def _feed_all(parser, pieces):
    out = []
    for piece in pieces:
        out += parser.feed(piece)
        assert parser.pending < parser.frame_size  # a bounded buffer
    return out


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.lists(st.integers(0, 600), max_size=8))
def test_parser_never_raises_and_accounts_for_every_byte(data, cuts):
    for ids in (IDS, SMALL_IDS, (19,)):
        parser = oi.StreamParser(ids)
        frames = _feed_all(parser, _chunks(data, cuts))
        # incremental, in any chunks, it finds exactly what a whole-stream brute force finds
        assert frames == _reference_scan(data, ids)
        accounted = parser.frames * parser.frame_size + parser.skipped_bytes + parser.pending
        assert accounted == len(data)
    assert oi.StreamParser(SMALL_IDS).feed(None) == []  # not bytes: nothing, and no exception


def _values(ids):
    return st.fixed_dictionaries(
        {i: st.integers(oi.PACKETS[i].low, oi.PACKETS[i].high) for i in ids}
    )


def _safe_noise(noise: bytes, length: int, last: bool) -> bytes:
    """`noise` with every 19 that is followed by the frame's length byte broken up.

    The byte after a segment is the next frame's header 19 (none after the last segment).
    """
    out = bytearray(noise)
    changed = True
    while changed:
        changed = False
        nxt = out + (b"" if last else bytes([19]))
        for k in range(len(out)):
            if out[k] == 19 and k + 1 < len(nxt) and nxt[k + 1] == length:
                if k + 1 < len(out):
                    out[k + 1] = (length + 1) % 256
                else:
                    out[k] = 20
                changed = True
                break
    return bytes(out)


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from([IDS, SMALL_IDS, oi.MODELS["create1"].stream_ids]),
    st.data(),
    st.lists(st.integers(0, 4000), max_size=12),
    st.booleans(),
)
def test_parser_recovers_every_frame_between_noise_exactly(ids, data, cuts, no_header_noise):
    """N₀ F₁ N₁ … F_k N_k in any chunks gives F₁ … F_k exactly, when no Nᵢ has a 19 followed
    by the frame's length byte (see `StreamParser`); or, simplest, has no 19 at all."""
    values = data.draw(st.lists(_values(ids), max_size=8))
    length = oi.frame_bytes(ids) - 3
    stream = bytearray()
    for k in range(len(values) + 1):
        noise = data.draw(st.binary(max_size=40))
        if no_header_noise:
            noise = noise.replace(b"\x13", b"\x14")
        else:
            noise = _safe_noise(noise, length, last=k == len(values))
        stream += noise
        if k < len(values):
            stream += oi.encode_frame(values[k], ids)
    parser = oi.StreamParser(ids)
    assert _feed_all(parser, _chunks(bytes(stream), cuts)) == values


def test_noise_segments_of_the_property_do_hold_headers():
    # the property is not vacuous: the noise it allows is full of 19s
    length = oi.frame_bytes(IDS) - 3
    noise = _safe_noise(bytes([19, length, 19, 19, 7, 19]), length, last=False)
    assert noise.count(19) >= 3 and bytes([19, length]) not in noise + b"\x13"


# --- observation and safety ---------------------------------------------------------------------


def _frame_values(model="create2", **overrides):
    values = {i: 0 for i in oi.MODELS[model].stream_ids}
    values.update({22: 15500, 23: -420, 25: 2700, 26: 3000, 35: 2, 41: 200, 42: -100})
    values.update({int(k[1:]): v for k, v in overrides.items()})
    return values


def test_observation_has_the_simulated_worlds_keys_dtypes_and_units():
    import jax

    from curio import envs

    values = _frame_values(p7=oi.BUMP_LEFT, p8=1, p19=-12, p20=90)
    obs = oi.observation(values, "create2")
    world = jax.eval_shape(envs.Pen().reset, jax.random.PRNGKey(0)).obs
    assert set(obs) == set(world) - {"image"}
    for key, value in obs.items():
        assert value.shape == world[key].shape and value.dtype == world[key].dtype, key
    assert obs["bump"].tolist() == [True, False]
    assert bool(obs["wall"])
    assert float(obs["distance"]) == pytest.approx(-0.012)
    assert float(obs["angle"]) == pytest.approx(math.pi / 2)
    assert float(obs["current"]) == -420 and float(obs["voltage"]) == 15500
    assert float(obs["charge"]) == 2700
    assert obs["velocity"].tolist() == pytest.approx([-0.1, 0.2])  # [left (42), right (41)]
    assert oi.observation(_frame_values(p7=oi.BUMP_RIGHT), "create1")["bump"].tolist() == [
        False,
        True,
    ]
    with pytest.raises(ValueError, match=r"missing: \[23\]"):
        oi.observation({k: v for k, v in values.items() if k != 23}, "create2")


def test_safety_reads_wheel_drops_cliffs_and_the_oi_mode():
    assert oi.safety(_frame_values()) == {"wheel_drop": False, "cliff": False, "oi_mode": "safe"}
    for bit in (oi.WHEEL_DROP_RIGHT, oi.WHEEL_DROP_LEFT, oi.WHEEL_DROP_CASTER):
        assert oi.safety(_frame_values(p7=bit | oi.BUMP_LEFT))["wheel_drop"]
    assert not oi.safety(_frame_values(p7=oi.BUMP_LEFT | oi.BUMP_RIGHT))["wheel_drop"]
    for cliff in oi.CLIFF_IDS:
        assert oi.safety({**_frame_values(), cliff: 1})["cliff"]
    assert oi.safety(_frame_values(p35=1))["oi_mode"] == "passive"
    assert oi.safety(_frame_values(p35=9))["oi_mode"] == "unknown"
    with pytest.raises(ValueError, match="safety needs"):
        oi.safety({7: 0})


def test_a_frame_whose_checksum_passes_by_chance_is_caught_by_the_documented_ranges():
    # issue 17: two bytes corrupted in a frame pass the 8-bit checksum about once in 256
    model = oi.MODELS["create2"]
    ids = model.stream_ids
    values = {i: 0 for i in ids} | {7: 2, 22: 16000, 23: -300, 24: 25, 25: 2500, 26: 3000}
    values |= {35: 2, 41: 200, 42: -200, 43: 1234, 44: -321}
    frame = oi.encode_frame(values, ids)
    rng = np.random.default_rng(0)
    ranges = oi.VALID_RANGES["create2"]
    plain_parser, checked_parser = oi.StreamParser(ids), oi.StreamParser(ids, ranges)

    def parse(parser, data):
        got = parser.feed(data)
        parser.reset()  # each frame on its own
        return got[0] if got else None

    passed = caught = 0
    positions = rng.integers(2, len(frame) - 1, (20_000, 2))
    flips = rng.integers(1, 256, (20_000, 2))
    for (i, j), (a, b) in zip(positions, flips, strict=True):
        if i == j:
            continue
        bad = bytearray(frame)
        bad[i] ^= int(a)
        bad[j] ^= int(b)
        plain = parse(plain_parser, bytes(bad))
        if plain is None:
            continue
        passed += 1  # the checksum passed (the two changes cancel out mod 256)
        checked = parse(checked_parser, bytes(bad))
        if checked is None:
            caught += 1
            assert oi.out_of_range(plain, model)
        else:
            assert not oi.out_of_range(checked, model)
    assert checked_parser.out_of_range == caught
    assert passed > 0 and caught > 0
    # what the ranges cannot catch: a change in a packet whose every value is valid (distance,
    # angle, current, the encoders, a voltage's low byte ...); they catch most of the rest
    assert caught / passed > 0.3, (caught, passed)  # 11 of the 29 that passed, with seed 0


def test_a_model_is_found_by_name_and_an_unknown_one_is_refused():
    assert oi.model_of("create2") is oi.MODELS["create2"]
    assert oi.model_of(oi.MODELS["create1"]) is oi.MODELS["create1"]
    with pytest.raises(ValueError, match=r"unknown Create model 'roomba'; allowed: \['create1'"):
        oi.model_of("roomba")
