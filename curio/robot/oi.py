"""The iRobot Create's Open Interface (OI) as pure functions on bytes.

Command encoders, the table of sensor packets for the Create and the Create 2, the sensor stream's
frames (build and parse), and the conversion of packet values into the simulated worlds'
observation. Standard library and NumPy only: no I/O, no threads, no clocks.

A sensor stream frame (Stream, opcode 148) is

    [19] [n] [id₁] [data₁ ...] [id₂] [data₂ ...] ... [checksum]

with n the number of bytes between the length byte and the checksum, two-byte values sent high
byte first, and the checksum chosen so that every byte from the header 19 to the checksum sums to
0 mod 256. The OI sends one frame every 15 ms.

Example:
    >>> from curio.robot import oi
    >>> oi.drive_direct(200, -200).hex(" ")          # right first, then left, mm/s
    '91 00 c8 ff 38'
    >>> frame = oi.encode_frame({7: 2, 23: -150}, [7, 23])
    >>> frame.hex(" ")
    '13 05 07 02 17 ff 6a 5f'
    >>> oi.StreamParser([7, 23]).feed(b"\\x00" + frame)
    [{7: 2, 23: -150}]

References:
    iRobot, "iRobot Create Open Interface (OI) Specification", 2006 ("Create OI" below):
    "Open Interface Command Reference" (opcodes and their data bytes), "Input Commands"
    (Sensors 142, Query List 149, Stream 148, Pause/Resume Stream 150) and "Sensor Packets"
    (ids 7–42 with their sizes, ranges and units).
    iRobot, "iRobot Create 2 Open Interface (OI) Specification based on the iRobot Roomba 600",
    2016 ("Create 2 OI" below): the same sections, plus Stop 173 and packets 43–58.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

__all__ = [
    "HEADER",
    "MODELS",
    "OI_MODES",
    "PACKETS",
    "SLOT_S",
    "VALID_RANGES",
    "Model",
    "Packet",
    "StreamParser",
    "check_stream_budget",
    "command_length",
    "decode_frame",
    "drive_direct",
    "drive_direct_mps",
    "encode_frame",
    "frame_bytes",
    "full",
    "model_of",
    "observation",
    "out_of_range",
    "packet",
    "passive",
    "pause_resume_stream",
    "query_list",
    "safe",
    "safety",
    "sensors",
    "start",
    "stop",
    "stream",
    "stream_capacity",
]

HEADER = 19  # the first byte of every stream frame (Create OI, "Stream")
SLOT_S = 0.015  # the OI sends one stream frame every 15 ms
BITS_PER_BYTE = 10  # 8N1: a start bit, eight data bits, a stop bit
MAX_WHEEL_MM_S = 500  # Drive Direct accepts −500 to 500 mm/s a wheel

OI_MODES = {0: "off", 1: "passive", 2: "safe", 3: "full"}  # packet 35 (Create OI, "OI Mode")

# opcodes (Create OI and Create 2 OI, "Open Interface Command Reference")
START, BAUD, CONTROL, SAFE, FULL = 128, 129, 130, 131, 132
SENSORS, DRIVE_DIRECT, STREAM, QUERY_LIST, PAUSE_RESUME_STREAM, STOP = 142, 145, 148, 149, 150, 173

# packet 7's bits (Create OI, "Bumps and Wheel Drops"; the Create 2 has no caster drop)
BUMP_RIGHT, BUMP_LEFT = 0x01, 0x02
WHEEL_DROP_RIGHT, WHEEL_DROP_LEFT, WHEEL_DROP_CASTER = 0x04, 0x08, 0x10
CLIFF_IDS = (9, 10, 11, 12)


# --- sensor packets -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Packet:
    """One sensor packet of the OI: what its bytes mean.

    Attributes:
      id: the packet id (7–58).
      name: a snake_case name, used for log keys (`sensors/<name>`).
      size: data bytes, 1 or 2 (two-byte values are sent high byte first).
      signed: whether the value is two's complement.
      unit: the unit of the raw value ("mm", "deg", "mA", "mV", "mAh", "degC", "mm/s",
        "counts", "bits" for bit fields, "" for a code or a count).
    """

    id: int
    name: str
    size: int
    signed: bool
    unit: str

    @property
    def low(self) -> int:
        """The smallest value the packet can carry."""
        return -(1 << (8 * self.size - 1)) if self.signed else 0

    @property
    def high(self) -> int:
        """The largest value the packet can carry."""
        return (1 << (8 * self.size - 1)) - 1 if self.signed else (1 << (8 * self.size)) - 1

    def encode(self, value: int) -> bytes:
        """The packet's data bytes for `value`, high byte first.

        Raises:
          ValueError: `value` is not an integer in [low, high].
        """
        value = _as_int(value, f"packet {self.id} ({self.name})")
        if not self.low <= value <= self.high:
            raise ValueError(
                f"packet {self.id} ({self.name}) carries {self.low}..{self.high}, got {value}"
            )
        return value.to_bytes(self.size, "big", signed=self.signed)

    def decode(self, data: bytes) -> int:
        """The value of the packet's `size` data bytes (high byte first)."""
        if len(data) != self.size:
            raise ValueError(
                f"packet {self.id} ({self.name}) has {self.size} data bytes, got {len(data)}"
            )
        return int.from_bytes(data, "big", signed=self.signed)


def _p(id_, name, size=1, signed=False, unit=""):
    return Packet(id=id_, name=name, size=size, signed=signed, unit=unit)


# Create OI, "Sensor Packets": ids 7–42, the same sizes and signedness on both models.
_COMMON = (
    _p(7, "bumps_wheel_drops", unit="bits"),
    _p(8, "wall"),
    _p(9, "cliff_left"),
    _p(10, "cliff_front_left"),
    _p(11, "cliff_front_right"),
    _p(12, "cliff_right"),
    _p(13, "virtual_wall"),
    _p(14, "overcurrents", unit="bits"),
    _p(16, "unused_16"),
    _p(17, "infrared"),
    _p(18, "buttons", unit="bits"),
    _p(19, "distance", 2, True, "mm"),
    _p(20, "angle", 2, True, "deg"),
    _p(21, "charging_state"),
    _p(22, "voltage", 2, False, "mV"),
    _p(23, "current", 2, True, "mA"),
    _p(24, "temperature", 1, True, "degC"),
    _p(25, "charge", 2, False, "mAh"),
    _p(26, "capacity", 2, False, "mAh"),
    _p(27, "wall_signal", 2),
    _p(28, "cliff_left_signal", 2),
    _p(29, "cliff_front_left_signal", 2),
    _p(30, "cliff_front_right_signal", 2),
    _p(31, "cliff_right_signal", 2),
    _p(34, "charging_sources", unit="bits"),
    _p(35, "oi_mode"),
    _p(36, "song_number"),
    _p(37, "song_playing"),
    _p(38, "stream_packets"),
    _p(39, "requested_velocity", 2, True, "mm/s"),
    _p(40, "requested_radius", 2, True, "mm"),
    _p(41, "requested_right_velocity", 2, True, "mm/s"),
    _p(42, "requested_left_velocity", 2, True, "mm/s"),
)
# ids whose meaning (not size) differs between the models
_CREATE1_ONLY = (
    _p(15, "unused_15"),
    _p(32, "cargo_bay_digital_inputs", unit="bits"),
    _p(33, "cargo_bay_analog_signal", 2),
)
# Create 2 OI, "Sensor Packets": 15 is Dirt Detect, 32–33 unused, and 43–58 are new.
_CREATE2_ONLY = (
    _p(15, "dirt_detect"),
    _p(32, "unused_32"),
    _p(33, "unused_33", 2),
    # signed per the Create 2 OI ("Range: −32768 – 32767 counts"); they roll over, so take
    # differences mod 2¹⁶ (libcreate reads them as unsigned, which is the same bytes)
    _p(43, "left_encoder_counts", 2, True, "counts"),
    _p(44, "right_encoder_counts", 2, True, "counts"),
    _p(45, "light_bumper", unit="bits"),
    _p(46, "light_bump_left_signal", 2),
    _p(47, "light_bump_front_left_signal", 2),
    _p(48, "light_bump_center_left_signal", 2),
    _p(49, "light_bump_center_right_signal", 2),
    _p(50, "light_bump_front_right_signal", 2),
    _p(51, "light_bump_right_signal", 2),
    _p(52, "infrared_left"),
    _p(53, "infrared_right"),
    _p(54, "left_motor_current", 2, True, "mA"),
    _p(55, "right_motor_current", 2, True, "mA"),
    _p(56, "main_brush_motor_current", 2, True, "mA"),
    _p(57, "side_brush_motor_current", 2, True, "mA"),
    _p(58, "stasis", unit="bits"),
)


def _table(*groups) -> dict[int, Packet]:
    return dict(sorted((p.id, p) for group in groups for p in group))


_BY_MODEL = {
    "create1": _table(_COMMON, _CREATE1_ONLY),
    "create2": _table(_COMMON, _CREATE2_ONLY),
}
# every id either model has; an id both have keeps its size and signedness on both (a test
# checks), so frames can be built and parsed without naming the model
PACKETS: dict[int, Packet] = {**_BY_MODEL["create1"], **_BY_MODEL["create2"]}


# The documented range of each packet's value, per model (iRobot Create Open Interface
# Specification, "Sensor Packets", and iRobot Create 2 Open Interface Specification, "Sensor
# Packets": each packet's "Range"), where it is narrower than what the bytes can carry. A frame
# whose 8-bit checksum passes by chance (one in 256 corrupted frames) almost always carries a value
# outside these: the parser rejects it (`StreamParser(ranges=...)`). Packets not listed here (the
# odometry 19, 20, the current 23, the radius 40, the encoders 43, 44, the motor currents 54–57,
# the dirt and IR characters 15, 16, 52, 53 on the Create 2) use every value their bytes can carry.
#
# Per packet, as the two specifications' "Range" lines give them (checked against the
# Create OI's packet pages and a transcription of the Create 2 OI's table):
#   both models: 8 wall, 9–12 cliffs, 13 virtual wall 0–1; 17 IR character 0–255; 21 charging
#   state 0–5 (codes 0 not charging … 5 charging fault); 22 voltage 0–65535 mV; 24 temperature
#   −128–127 °C; 25 charge and 26 capacity 0–65535 mAh; 28–31 cliff signals 0–4095; 34 charging
#   sources 0–3 (bit 0 internal charger, bit 1 home base); 35 OI mode 0–3 (off, passive, safe,
#   full); 37 song playing 0–1; 39 requested velocity, 41, 42 requested wheel velocities
#   −500–500 mm/s.
#   14 overcurrents: 0–31 on the Create (bits 0–4: low side drivers 1, 0, 2, right and left
#   wheel); the Create 2's "Wheel Overcurrents" use bits 0 (side brush), 2 (main brush), 3, 4
#   (right, left wheel) with bit 1 reserved. Some transcriptions give it 0–29 (the largest value
#   without bit 1); curio keeps 0–31, the bits' range, rather than reject a frame for a reserved
#   bit.
#   The Create 2's charging state is 0–5 as well: its OI lists the same six codes (one
#   transcription's 0–6 names no seventh).
_RANGES_COMMON = {
    8: (0, 1), 9: (0, 1), 10: (0, 1), 11: (0, 1), 12: (0, 1), 13: (0, 1),
    14: (0, 31), 17: (0, 255), 21: (0, 5), 22: (0, 65535), 24: (-128, 127),
    25: (0, 65535), 26: (0, 65535), 28: (0, 4095), 29: (0, 4095), 30: (0, 4095),
    31: (0, 4095), 34: (0, 3), 35: (0, 3), 37: (0, 1), 39: (-500, 500), 41: (-500, 500),
    42: (-500, 500),
}  # fmt: skip
VALID_RANGES: dict[str, dict[int, tuple[int, int]]] = {
    # Create: 7 bumps and wheel drops 0–31 (bit 4 the caster drop); 15, 16 unused, always 0;
    # 18 buttons 0–5 (bit 0 Play, bit 2 Advance); 27 wall signal 0–4095; 32 cargo bay digital
    # inputs 0–31; 33 cargo bay analog signal 0–1023 (10 bits); 36 song number 0–15; 38 stream
    # packets 0–43
    "create1": {
        **_RANGES_COMMON,
        7: (0, 31), 15: (0, 0), 16: (0, 0), 18: (0, 5), 27: (0, 4095), 32: (0, 31),
        33: (0, 1023), 36: (0, 15), 38: (0, 43),
    },
    # Create 2: 7 bumps and wheel drops 0–15 (no caster drop); 18 buttons 0–255 (eight);
    # 27 wall signal 0–1023; 36 song number 0–4; 38 stream packets 0–108; 45 light bumper
    # 0–127; 46–51 light bump signals 0–4095; 58 stasis 0–3 (bit 0 toggling, bit 1 disabled)
    "create2": {
        **_RANGES_COMMON,
        7: (0, 15), 18: (0, 255), 27: (0, 1023), 36: (0, 4), 38: (0, 108), 45: (0, 127),
        46: (0, 4095), 47: (0, 4095), 48: (0, 4095), 49: (0, 4095), 50: (0, 4095),
        51: (0, 4095), 58: (0, 3),
    },
}  # fmt: skip


def out_of_range(values: Mapping[int, int], model: Model | str) -> list[tuple[int, int, tuple]]:
    """(packet id, value, (low, high)) of every value outside its documented range on `model`.

    Example:
      >>> out_of_range({35: 2, 41: 200}, "create2")
      []
      >>> out_of_range({35: 9, 41: 200}, "create2")
      [(35, 9, (0, 3))]
    """
    table = VALID_RANGES[model_of(model).name]
    bad = []
    for i, v in values.items():
        r = table.get(i)
        if r is not None and not r[0] <= v <= r[1]:
            bad.append((i, v, r))
    return bad


@dataclasses.dataclass(frozen=True)
class Model:
    """A Create model as the OI sees it.

    Attributes:
      name: "create1" or "create2".
      baud: the OI's serial speed, bits/s (Create: 57600; Create 2: 115200).
      packets: the sensor packet ids it answers, sorted.
      stream_ids: the packets curio streams by default, in stream order.
      wheel_base: distance between the drive wheels, m.
      max_speed: Drive Direct's limit, m/s (500 mm/s).
    """

    name: str
    baud: int
    packets: tuple[int, ...]
    stream_ids: tuple[int, ...]
    wheel_base: float
    max_speed: float = 0.5

    def packet(self, id_: int) -> Packet:
        """The packet `id_` of this model (ValueError if it has none)."""
        return packet(id_, self)


_DEFAULT_STREAM = (7, 8, 9, 10, 11, 12, 19, 20, 21, 22, 23, 24, 25, 26, 35, 41, 42)
MODELS: dict[str, Model] = {
    "create1": Model(
        name="create1",
        baud=57600,
        packets=tuple(_BY_MODEL["create1"]),
        stream_ids=_DEFAULT_STREAM,
        wheel_base=0.258,
    ),
    "create2": Model(
        name="create2",
        baud=115200,
        packets=tuple(_BY_MODEL["create2"]),
        stream_ids=(*_DEFAULT_STREAM, 43, 44),
        wheel_base=0.235,
    ),
}


def model_of(model: Model | str) -> Model:
    """The `Model` named `model` ("create1", "create2"), or `model` itself if it is one.

    Raises:
      ValueError: an unknown name, with the names allowed.
    """
    if isinstance(model, Model):
        return model
    if model not in MODELS:
        raise ValueError(f"unknown Create model {model!r}; allowed: {sorted(MODELS)}")
    return MODELS[model]


def packet(id_: int, model: Model | str | None = None) -> Packet:
    """The sensor packet `id_`, of `model` when given (its own name for ids whose meaning differs).

    Raises:
      ValueError: no such single packet (group packets 0–6 and 100–107 are not in the table), or
        `model` has none with that id.
    """
    table = PACKETS if model is None else _BY_MODEL[model_of(model).name]
    if isinstance(id_, bool) or not isinstance(id_, numbers.Integral) or int(id_) not in table:
        where = "either model" if model is None else f"the {model_of(model).name}"
        raise ValueError(
            f"no sensor packet {id_!r} on {where}; single packets are "
            f"{min(table)}..{max(table)} (group packets are not supported)"
        )
    return table[int(id_)]


def _packets(ids: Iterable[int], what: str) -> tuple[Packet, ...]:
    ids = tuple(ids)
    if not ids:
        raise ValueError(f"{what}: give at least one packet id")
    if len(set(ids)) != len(ids):
        raise ValueError(f"{what}: packet ids must not repeat, got {list(ids)}")
    return tuple(packet(i) for i in ids)


# --- commands -----------------------------------------------------------------------------------


def start() -> bytes:
    """Start (128): opens the OI in Passive mode; also how to return to Passive."""
    return bytes([START])


def passive() -> bytes:
    """Passive mode, which the OI enters on Start (128): sensors stream, actuators stop."""
    return start()


def safe() -> bytes:
    """Safe (131): actuators obey, and a wheel drop or cliff stops them and drops to Passive."""
    return bytes([SAFE])


def full() -> bytes:
    """Full (132): actuators obey and the OI's safety reactions are off."""
    return bytes([FULL])


def stop(model: Model | str | None = None) -> bytes:
    """Stop (173, Create 2 OI only): closes the OI; the robot stops streaming and can sleep.

    Args:
      model: when given, a Create 1 is refused: its OI has no opcode 173.

    Raises:
      ValueError: `model` is the Create 1.
    """
    if model is not None and model_of(model).name == "create1":
        raise ValueError("Stop (173) exists on the Create 2 only; the Create 1's OI has none")
    return bytes([STOP])


def _as_int(value, what: str) -> int:
    """`value` as an int: an int, or a float (or NumPy number) whose value is a whole number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, numbers.Integral):
        return int(value)
    if not math.isfinite(value) or value != math.floor(value):
        raise ValueError(f"{what} must be a whole number, got {value!r}")
    return int(value)


def drive_direct(right_mm_s: int, left_mm_s: int) -> bytes:
    """Drive Direct (145): each wheel's velocity, right wheel first, in mm/s.

        [145] [right high] [right low] [left high] [left low]      (signed 16 bit, ±500)

    Rounding rule: the velocities are taken exactly; an int or a whole-valued float is accepted,
    a fractional one is refused (use `drive_direct_mps`, which rounds to the nearest mm/s).

    Args:
      right_mm_s: right wheel velocity, −500..500 mm/s (positive forward).
      left_mm_s: left wheel velocity, −500..500 mm/s.

    Raises:
      ValueError: a velocity that is not a whole number in −500..500.

    References:
      Create OI and Create 2 OI, "Drive Direct" (opcode 145).
    """
    values = []
    for name, v in (("right_mm_s", right_mm_s), ("left_mm_s", left_mm_s)):
        v = _as_int(v, f"Drive Direct {name}")
        if not -MAX_WHEEL_MM_S <= v <= MAX_WHEEL_MM_S:
            raise ValueError(
                f"Drive Direct {name} must be in -{MAX_WHEEL_MM_S}..{MAX_WHEEL_MM_S} mm/s, got {v}"
            )
        values.append(v)
    right, left = values
    return (
        bytes([DRIVE_DIRECT])
        + right.to_bytes(2, "big", signed=True)
        + left.to_bytes(2, "big", signed=True)
    )


def mps_to_mm_s(v: float, max_speed: float = 0.5) -> int:
    """A wheel speed in m/s as Drive Direct's mm/s: clipped to ±max_speed, nearest mm/s.

    Ties round away from zero (0.0005 m/s → 1 mm/s), so a command and its negation send
    velocities of equal size.

    Raises:
      ValueError: `v` is not a finite number.
    """
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise ValueError(f"a wheel speed must be a finite number of m/s, got {v!r}")
    limit = round(1000 * max_speed)
    mm = math.floor(abs(float(v)) * 1000 + 0.5)
    return int(math.copysign(min(mm, limit), v)) if mm else 0


def drive_direct_mps(left: float, right: float) -> bytes:
    """Drive Direct from the agent's command [left, right] in m/s (sent right wheel first).

    Each speed is clipped to ±0.5 m/s and rounded to the nearest mm/s (`mps_to_mm_s`).

    Raises:
      ValueError: a speed that is not a finite number (NaN from a learner must not drive).
    """
    return drive_direct(mps_to_mm_s(right), mps_to_mm_s(left))


def stream(ids: Sequence[int]) -> bytes:
    """Stream (148): the OI sends a frame of these packets every 15 ms, in this order.

        [148] [N] [id₁] ... [id_N]

    Raises:
      ValueError: no ids, a repeated id, an unknown or group id, or a frame whose length byte
        would exceed 255.
    """
    packets = _packets(ids, "Stream")
    if frame_bytes(ids) - 3 > 255:
        raise ValueError(f"Stream: a frame of {list(ids)} has over 255 bytes of packets")
    return bytes([STREAM, len(packets), *(p.id for p in packets)])


def pause_resume_stream(on: bool) -> bytes:
    """Pause/Resume Stream (150): [150] [0] pauses the stream, [150] [1] resumes it."""
    if not isinstance(on, bool | np.bool_):
        raise ValueError(f"pause_resume_stream takes a bool (True resumes), got {on!r}")
    return bytes([PAUSE_RESUME_STREAM, int(bool(on))])


def sensors(id_: int) -> bytes:
    """Sensors (142): ask once for one packet; the OI answers with its data bytes only."""
    return bytes([SENSORS, packet(id_).id])


def query_list(ids: Sequence[int]) -> bytes:
    """Query List (149): ask once for several packets; the OI answers their data, in order.

    [149] [N] [id₁] ... [id_N]
    """
    packets = _packets(ids, "Query List")
    if len(packets) > 255:
        raise ValueError(f"Query List takes at most 255 ids, got {len(packets)}")
    return bytes([QUERY_LIST, len(packets), *(p.id for p in packets)])


# data bytes after each opcode (Create OI and Create 2 OI, "Open Interface Command Reference");
# None: the count follows from the first data bytes (see `command_length`)
_DATA_BYTES = {
    "create1": {
        128: 0, 129: 1, 130: 0, 131: 0, 132: 0, 134: 0, 135: 0, 136: 1, 137: 4, 138: 1,
        139: 3, 140: None, 141: 1, 142: 1, 143: 0, 144: 3, 145: 4, 147: 1, 148: None,
        149: None, 150: 1, 151: 1, 152: None, 153: 0, 154: 0, 155: 1, 156: 2, 157: 2, 158: 1,
    },
    "create2": {
        7: 0, 128: 0, 129: 1, 131: 0, 132: 0, 133: 0, 134: 0, 135: 0, 136: 0, 137: 4, 138: 1,
        139: 3, 140: None, 141: 1, 142: 1, 143: 0, 144: 3, 145: 4, 146: 4, 148: None,
        149: None, 150: 1, 162: 2, 163: 4, 164: 4, 165: 1, 167: 15, 168: 3, 173: 0,
    },
}  # fmt: skip


def command_length(model: Model | str, data: bytes) -> int | None:
    """The length of the command that starts `data`, opcode included, as `model`'s OI reads it.

    Returns 0 for a byte that is not an opcode of the model (the OI ignores it), None while
    `data` is too short to tell (Song 140, Stream 148, Query List 149 and Script 152 carry their
    own counts).
    """
    if not data:
        return None
    table = _DATA_BYTES[model_of(model).name]
    op = data[0]
    if op not in table:
        return 0
    fixed = table[op]
    if fixed is not None:
        return 1 + fixed
    if op == 140:  # Song: [140] [number] [length N] then N (note, duration) pairs
        return None if len(data) < 3 else 3 + 2 * data[2]
    # Stream, Query List, Script: [op] [N] then N bytes
    return None if len(data) < 2 else 2 + data[1]


# --- stream frames ------------------------------------------------------------------------------


def frame_bytes(ids: Sequence[int]) -> int:
    """Bytes in one stream frame of `ids`: header, length, an id and data for each, checksum.

    >>> frame_bytes(MODELS["create2"].stream_ids)
    51
    """
    return 3 + sum(1 + p.size for p in _packets(ids, "frame_bytes"))


def stream_capacity(baud: int) -> int:
    """The most bytes a 15 ms stream slot carries at `baud` (10 bits a byte): 86 at 57600."""
    if isinstance(baud, bool) or not isinstance(baud, numbers.Integral) or baud <= 0:
        raise ValueError(f"baud must be a positive int, got {baud!r}")
    return math.floor(baud / BITS_PER_BYTE * SLOT_S + 1e-9)


def check_stream_budget(ids: Sequence[int], baud: int) -> int:
    """Check that a stream frame of `ids` fits the OI's 15 ms slot at `baud`; its bytes if so.

    The Create OI ("Stream") leaves it to the user not to request more than the baud rate
    carries in 15 ms; a frame that does not fit corrupts the stream.

    Raises:
      ValueError: the frame has more bytes than `stream_capacity(baud)`.
    """
    need, have = frame_bytes(ids), stream_capacity(baud)
    if need > have:
        raise ValueError(
            f"a stream frame of packets {list(ids)} is {need} bytes, but a 15 ms slot at {baud} "
            f"baud carries at most {have} (10 bits a byte): stream fewer or smaller packets"
        )
    return need


def encode_frame(values: Mapping[int, int], ids: Sequence[int]) -> bytes:
    """The stream frame the OI sends for `values` of the packets `ids`, checksum included.

    Raises:
      ValueError: an id missing from `values`, or a value out of its packet's range.
    """
    packets = _packets(ids, "encode_frame")
    missing = [p.id for p in packets if p.id not in values]
    if missing:
        raise ValueError(f"encode_frame: no value for packets {missing}")
    body = bytearray()
    for p in packets:
        body.append(p.id)
        body += p.encode(values[p.id])
    if len(body) > 255:
        raise ValueError(f"encode_frame: {len(body)} bytes of packets do not fit a length byte")
    frame = bytearray([HEADER, len(body)]) + body
    frame.append(-sum(frame) & 0xFF)
    return bytes(frame)


def decode_frame(
    frame: bytes, ids: Sequence[int], ranges: Mapping[int, tuple[int, int]] | None = None
) -> dict[int, int] | None:
    """The values in one whole frame of `ids`, or None if it is not exactly a valid frame
    (with `ranges`, e.g. `VALID_RANGES[model]`: or holds a value outside its range)."""
    parser = StreamParser(ids, ranges)
    if len(frame) != parser.frame_size:
        return None
    return parser._parse_at(bytes(frame), 0)


class StreamParser:
    """Finds the checksum-valid frames of a sensor stream of `packet_ids` in a byte stream.

    `feed(data)` takes bytes as they arrive, in chunks of any size, and returns the frames that
    are complete now, oldest first. A candidate frame starts at a header byte 19 and is accepted
    when (1) its length byte equals the one the requested packets give, (2) each packet id is
    the one requested, in order, and (3) its bytes sum to 0 mod 256. When any check fails the
    parser rescans from the byte after that header, so a 19 in a payload or in line noise
    costs nothing but the one candidate: a real frame that began inside the rejected one is
    still found. (libcreate's SerialStream goes back to hunting for a header after the
    rejected bytes, and loses such a frame.) The buffer holds at most one frame's bytes after
    each `feed`.

    What it guarantees: for valid frames F₁ … F_k of these packets and noise segments N₀ … N_k,
    the stream N₀ F₁ N₁ F₂ … F_k N_k, split anywhere across `feed` calls, gives exactly
    F₁ … F_k's values, in order, provided no noise segment holds a 19 followed by the frame's
    length byte (the byte after the last of Nᵢ being Fᵢ₊₁'s header 19). Noise without a 19 is
    the simplest case. Proof sketch: a candidate at a 19 in noise fails check (1) on a byte of
    the noise or on Fᵢ₊₁'s header, and is dropped before it reaches into Fᵢ₊₁; so the scan
    arrives at each Fᵢ's header, accepts Fᵢ whole and continues after it. Arbitrary noise can
    itself contain a valid frame, which no parser could tell from a real one.

    Attributes:
      ids: the requested packet ids, in stream order.
      frame_size: bytes in one frame.
      frames: valid frames returned so far.
      bad_frames: candidates rejected (wrong length byte, packet id, checksum, or a value
        outside its documented range).
      rejected_frames: bad frames counted once each: candidates that start inside the span of
        one rejected before them (a 19 in its payload) are not counted again. The link's
        `parse_errors`.
      out_of_range: of the candidates, the checksum-valid frames rejected for a value out of range.
      skipped_bytes: bytes dropped outside valid frames (noise, and rejected candidates' bytes).

    Args:
      packet_ids: the streamed packets, in stream order.
      ranges: optional packet id -> (low, high), e.g. `VALID_RANGES[model.name]`: a frame whose
        checksum passes but holds a value outside its range is rejected like a bad checksum
        (an 8-bit sum lets one corrupted frame in 256 through).
    """

    def __init__(
        self, packet_ids: Sequence[int], ranges: Mapping[int, tuple[int, int]] | None = None
    ):
        self._packets = _packets(packet_ids, "StreamParser")
        self._ranges = tuple(
            (p.id, *ranges[p.id]) for p in self._packets if ranges and p.id in ranges
        )
        self.out_of_range = 0
        self.ids = tuple(p.id for p in self._packets)
        self.frame_size = frame_bytes(self.ids)
        self._length = self.frame_size - 3
        if self._length > 255:
            raise ValueError(f"StreamParser: a frame of {list(self.ids)} exceeds a length byte")
        # (offset of the id byte, packet) within a frame
        layout, offset = [], 2
        for p in self._packets:
            layout.append((offset, p))
            offset += 1 + p.size
        self._layout = tuple(layout)
        self._buffer = bytearray()
        self.frames = 0
        self.bad_frames = 0
        self.rejected_frames = 0
        self._reject_end = 0  # where the last rejected candidate's span ends, in the buffer
        self.skipped_bytes = 0

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect); the counters stay."""
        self.skipped_bytes += len(self._buffer)
        self._buffer.clear()
        self._reject_end = 0

    @property
    def pending(self) -> int:
        """Bytes held for a frame that is not complete yet."""
        return len(self._buffer)

    def _parse_at(self, buf: bytes, i: int) -> dict[int, int] | None:
        """The values of a valid frame at buf[i:], whole in `buf`, or None."""
        if buf[i] != HEADER or buf[i + 1] != self._length:
            return None
        end = i + self.frame_size
        values = {}
        for offset, p in self._layout:
            if buf[i + offset] != p.id:
                return None
            start = i + offset + 1
            values[p.id] = int.from_bytes(buf[start : start + p.size], "big", signed=p.signed)
        if sum(buf[i:end]) & 0xFF:
            return None
        for id_, low, high in self._ranges:
            if not low <= values[id_] <= high:
                self.out_of_range += 1
                return None
        return values

    def _ids_so_far_ok(self, buf, i: int, n: int) -> bool:
        """Whether the id bytes of a frame starting at i that have arrived are the right ones."""
        for offset, p in self._layout:
            if i + offset >= n:
                return True
            if buf[i + offset] != p.id:
                return False
        return True

    def feed(self, data: bytes) -> list[dict[int, int]]:
        """Take the next bytes of the stream; the frames completed by them, oldest first.

        Never raises on any bytes. Each frame maps packet id to its value (signed where the
        packet is).
        """
        try:
            self._buffer += bytes(data)
        except TypeError:
            return []  # not bytes: nothing to parse (never raise into the reader thread)
        buf = self._buffer
        out: list[dict[int, int]] = []
        i, n, size = 0, len(buf), self.frame_size

        def reject(at: int) -> None:
            # a candidate inside the span of one rejected before it is the same bad frame
            self.bad_frames += 1
            self.skipped_bytes += 1
            if at >= self._reject_end:
                self.rejected_frames += 1
                self._reject_end = at + size

        while True:
            j = buf.find(HEADER, i)
            if j < 0:
                self.skipped_bytes += n - i
                i = n
                break
            self.skipped_bytes += j - i
            i = j
            if n - i >= 2 and buf[i + 1] != self._length:
                reject(i)  # a wrong length byte: fail early, no need to wait
                i += 1
                continue
            if n - i < size:
                if self._ids_so_far_ok(buf, i, n):
                    break  # maybe a frame: wait for the rest of it
                reject(i)  # a wrong packet id already: no need to wait either
                i += 1
                continue
            values = self._parse_at(buf, i)
            if values is None:
                reject(i)
                i += 1
                continue
            out.append(values)
            self.frames += 1
            i += size
        del buf[:i]
        self._reject_end = max(0, self._reject_end - i)
        return out


# --- sensor values to an observation ------------------------------------------------------------

_OBSERVATION_IDS = (7, 8, 19, 20, 22, 23, 25, 41, 42)


def _require(values: Mapping[int, int], ids: Sequence[int], what: str) -> None:
    missing = [i for i in ids if i not in values]
    if missing:
        raise ValueError(
            f"{what} needs sensor packets {list(ids)}; these are missing: {missing} "
            "(add them to the stream)"
        )


def observation(values: Mapping[int, int], model: Model | str) -> dict[str, np.ndarray]:
    """The sensor part of a simulated world's observation, from one frame's packet values.

    The same keys, dtypes, shapes and units as `curio.envs.world.CreateWorld`'s observation, all
    but `image`:

        bump      bool [2]   [left, right]        packet 7 bits 1, 0
        wall      bool []                          packet 8
        distance  float32 [] m                     packet 19 (mm) / 1000
        angle     float32 [] rad, ccw positive     packet 20 (degrees) · π/180
        current   float32 [] mA, < 0 discharging   packet 23
        voltage   float32 [] mV                    packet 22
        charge    float32 [] mAh                   packet 25
        velocity  float32 [2] m/s [left, right]    packets 42, 41 (requested, mm/s) / 1000

    Distance and angle are what the OI reports: the motion since the previous frame (use
    `Link.take`, which sums them over every frame since the previous cycle).

    Args:
      values: packet id -> value, as `StreamParser.feed` returns.
      model: the Create model (its packet table; the conversions are the same on both).

    Raises:
      ValueError: a packet the observation needs is missing.
    """
    model_of(model)
    _require(values, _OBSERVATION_IDS, "observation")
    bits = values[7]
    return {
        "bump": np.array([bool(bits & BUMP_LEFT), bool(bits & BUMP_RIGHT)]),
        "wall": np.asarray(bool(values[8])),
        "distance": np.asarray(values[19] / 1000.0, np.float32),
        "angle": np.asarray(math.radians(values[20]), np.float32),
        "current": np.asarray(values[23], np.float32),
        "voltage": np.asarray(values[22], np.float32),
        "charge": np.asarray(values[25], np.float32),
        "velocity": np.array([values[42] / 1000.0, values[41] / 1000.0], np.float32),
    }


def safety(values: Mapping[int, int]) -> dict:
    """What the OI's safety reactions look at, from one frame's packet values.

    Returns:
      `wheel_drop` (any wheel drop bit of packet 7: right, left, and the Create 1's caster),
      `cliff` (any of the cliff packets 9–12), `oi_mode` (packet 35 as "off", "passive",
      "safe" or "full"; "unknown" for a code outside 0–3). In Safe mode either of the first two
      makes the OI stop the wheels and drop to Passive (Create OI, "Safe Mode").

    Raises:
      ValueError: packet 7, 9–12 or 35 is missing.
    """
    _require(values, (7, *CLIFF_IDS, 35), "safety")
    return {
        "wheel_drop": bool(values[7] & (WHEEL_DROP_RIGHT | WHEEL_DROP_LEFT | WHEEL_DROP_CASTER)),
        "cliff": any(bool(values[i]) for i in CLIFF_IDS),
        "oi_mode": OI_MODES.get(values[35], "unknown"),
    }
